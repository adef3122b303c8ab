"""Shared words and units live once, in torsion/vocabulary.py: no other module restates the
measurement places or the rpm <-> rad/s factor (the files others are rewriting are listed, each
a known place still to move)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("ingest", "model", "calib", "reports", "torsion", "sample_data")
# still to move (their owners are rewriting them): file -> how many places
KNOWN = {
    "model/engine/parameters.py": 1,
    "model/linear.py": 1,
    "model/modal.py": 1,
    "model/sensors.py": 1,
    "model/nonlinear.py": 1,
    "ingest/speed.py": 1,
    "torsion/cli/model.py": 2,
    "sample_data/generate.py": 1,
}
PATTERNS = (
    re.compile(r"60(\.0)? / \(2(\.0)? \* (math|np)\.pi\)"),  # rad/s -> rpm
    re.compile(r"(math|np)\.pi / 30(\.0)?\b"),  # rpm -> rad/s
    re.compile(r"2(\.0)? \* (math|np)\.pi / 60(\.0)?\b"),
    re.compile(r"\* 60 / (6\.28|\(\s*2(\.0)? \* (3\.14159|math\.pi|np\.pi))"),
    re.compile(r'"flywheel", "gearbox_input", "gearbox_output", "middle_axle"'),
)


def _places(text: str) -> int:
    return sum(len(p.findall(text)) for p in PATTERNS)


def test_the_patterns_find_what_they_stand_for():
    assert _places("x = speed * 60.0 / (2.0 * math.pi)\n") == 1
    assert _places("RPM = 2.0 * math.pi / 60.0  # rad/s per rpm\n") == 1
    assert _places('P = ("flywheel", "gearbox_input", "gearbox_output", "middle_axle", "r")\n') == 1
    assert _places("hz = order * rpm / 60.0\n") == 0  # revolutions per second: no rad/s


def test_places_and_rpm_conversion_only_in_the_vocabulary():
    found = {}
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel == "torsion/vocabulary.py":
                continue
            count = _places(path.read_text(encoding="utf-8"))
            if count:
                found[rel] = count
    extra = {k: v for k, v in found.items() if v > KNOWN.get(k, 0)}
    assert not extra, f"use torsion.vocabulary (PLACES, rpm_from_rad_s, RAD_S_PER_RPM): {extra}"


@pytest.mark.parametrize("rpm", [0.0, 1.0, 850.0, 2200.0])
def test_the_conversions(rpm):
    from torsion.vocabulary import RAD_S_PER_RPM, RPM_PER_RAD_S, rad_s_from_rpm, rpm_from_rad_s

    # one revolution a minute is 2 pi radians in 60 s
    assert rad_s_from_rpm(rpm) == pytest.approx(rpm * 2 * math.pi / 60, rel=1e-15)
    assert rpm_from_rad_s(rad_s_from_rpm(rpm)) == pytest.approx(rpm, rel=1e-15, abs=1e-12)
    assert RAD_S_PER_RPM * RPM_PER_RAD_S == pytest.approx(1.0, rel=1e-15)
