"""The noisy-slow-shaft campaign of issue 24 (a test and ``benchmarks/wheels.py`` build it): one
10th-gear full-load WOT run-up simulated as pickup pulses, the three 128-tooth shafts behind the
gearbox with 0.15 V of noise (their pickups give 0.2-0.7 V at those speeds, so they lose pulses
for spans), and the manifest that ingests it (teeth only, as a user writes it)."""

from __future__ import annotations

from pathlib import Path

from torsion.cli.main import main

WHEELS = (
    ("flywheel", 132),
    ("gearbox_input", 60),
    ("gearbox_output", 128),
    ("middle_axle", 128),
    ("rear_axle", 128),
)
SLOW = tuple(place for place, teeth in WHEELS if teeth == 128)
NOISE_V = 0.15


def noisy_slow_shaft_campaign(folder: Path, stiffness_nm_deg: float = 400.0) -> Path:
    """Simulate the log into ``folder`` (damper main stiffness ``stiffness_nm_deg``, the truth)
    and write its manifest; returns the manifest's path."""
    simulated = "".join(
        f'[[sensors]]\nchannel = "{place}"\nteeth = {teeth}\n'
        + (f"noise_v = {NOISE_V}\nseed = {seed}\n" if place in SLOW else "")
        + "\n"
        for seed, (place, teeth) in enumerate(WHEELS)
    )
    sensors = folder / "sensors.toml"
    sensors.write_text(simulated, encoding="utf-8")
    log = folder / "g10_full_wot.mcap"
    args = ["simulate", "--gear", "10", "--load", "full", "--throttle", "wot", "--pulses"]
    args += ["--sensors", str(sensors), "--set", f"damper.main_stiffness={stiffness_nm_deg} Nm/deg"]
    if main([*args, "--out", str(log), "--quiet"]) != 0:
        raise RuntimeError(f"torsion simulate {' '.join(args)} failed")
    teeth = "".join(f'[[sensors]]\nchannel = "{p}"\nteeth = {t}\n\n' for p, t in WHEELS)
    manifest = folder / "campaign.toml"
    manifest.write_text(
        f'[campaign]\nname = "noisy slow shafts"\n\n{teeth}[[files]]\npath = "{log.name}"\n'
        'gear = 10\nload = "full"\nthrottle = "wot"\n',
        encoding="utf-8",
    )
    return manifest
