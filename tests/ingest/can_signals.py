"""A CAN-only run-up through a resonance, as J1939 signals (shared by tests/ingest/test_wheels.py
and benchmarks/wheels.py: issue 24, runs keep their resonance band)."""

from __future__ import annotations

import numpy as np


def can_only_run_up(output_swing: float = 0.15, seed: int = 0):
    """J1939 signals of a CAN-only run-up 650 -> 1950 rpm (12 s) through a 3rd-order resonance
    at 820 rpm (89 rpm peak): engine speed (SPN 190, 100 Hz), output-shaft speed (SPN 191,
    10 Hz, ``output_swing`` relative fluctuation at the peak), pedal (SPN 91, 20 Hz)."""
    import pandas as pd

    rng = np.random.default_rng(seed)
    fs = 3200.0
    t = np.arange(0.0, 14.0, 1.0 / fs)
    rpm = np.interp(t, [0.0, 1.0, 13.0, 14.0], [650.0, 650.0, 1950.0, 1950.0])
    angle = 2 * np.pi * np.cumsum(rpm / 60.0) / fs
    amplitude = 89.0 / np.sqrt(1.0 + ((rpm - 820.0) / 25.0) ** 2)
    phase = np.arctan2(1.0, (820.0 - rpm) / 25.0)
    engine = rpm + amplitude * np.sin(3 * angle - phase)
    output = rpm / 1.3 * (1.0 + output_swing * amplitude / 89.0 * np.sin(3 * angle - phase - 1))
    rows = []
    for spn, period, values in (
        (190, 0.01, np.round(engine / 0.125) * 0.125),
        (191, 0.1, np.round(output / 0.125) * 0.125),
        (91, 0.05, np.where(t > 0.8, 100.0, 0.0)),
    ):
        times = np.arange(rng.uniform(0.0, period), t[-1], period)
        rows.append(
            pd.DataFrame(
                {
                    "time_s": times,
                    "spn": spn,
                    "value": np.interp(times, t, values),
                    "source_address": 0,
                }
            )
        )
    table = pd.concat(rows, ignore_index=True)
    return table.sort_values("time_s", kind="stable").reset_index(drop=True)
