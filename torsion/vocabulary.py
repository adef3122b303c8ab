"""The workbench's shared words: measurement places, throttle words, load words.

Every layer uses these (ingest names its channels by place, the model reports its speeds by
place, calibration pairs targets with places, the report draws them), so they are defined once
here, below every package.
"""

from __future__ import annotations

import math

# Measurement places along the driveline, engine to wheels (each speed in its own shaft's rpm).
PLACES: tuple[str, ...] = (
    "flywheel",
    "gearbox_input",
    "gearbox_output",
    "middle_axle",
    "rear_axle",
)

# Shaft speed units: rpm at the edges (files, command line, reports), rad/s inside.
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
RAD_S_PER_RPM = 2.0 * math.pi / 60.0


def rpm_from_rad_s(speed_rad_s):
    """A shaft speed (float or array) in rad/s as rpm."""
    return speed_rad_s * 60.0 / (2.0 * math.pi)


def rad_s_from_rpm(speed_rpm):
    """A shaft speed (float or array) in rpm as rad/s."""
    return speed_rpm * (2.0 * math.pi) / 60.0


# Throttle words of a run: wide-open throttle and part-open throttle (the study's 50 %).
THROTTLES: dict[str, float] = {"wot": 1.0, "pot": 0.5}

# Load words of a run: the preset truck's empty and fully laden masses come from its parameter
# set (vehicle.empty_mass, vehicle.full_mass); any other load is a mass in kg.
LOADS: tuple[str, ...] = ("empty", "full")


def throttle_fraction(word_or_number: str | float) -> float:
    """``"wot"`` → 1.0, ``"pot"`` → 0.5, a number 0–1 as it is; ValueError otherwise."""
    if isinstance(word_or_number, str):
        text = word_or_number.strip().lower()
        if text in THROTTLES:
            return THROTTLES[text]
        try:
            value = float(text.rstrip("%")) / (100.0 if text.endswith("%") else 1.0)
        except ValueError:
            raise ValueError(
                f"throttle {word_or_number!r}: expected 'wot', 'pot' or a number 0-1"
            ) from None
    else:
        value = float(word_or_number)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"throttle {word_or_number!r}: expected 'wot', 'pot' or a number 0-1")
    return value
