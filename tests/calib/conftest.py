"""Shared builders of the calibration tests: campaign folders of analytic runs, a dask cluster."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.sampled import write_sampled_csv
from torsion.ingest.tracking.synthetic import OrderComponent, SyntheticChannel, swept_run


def write_campaign(folder, runs, shuffle_hz: float = 3.3, tip_ins=(), extra=None):
    """A campaign folder as `torsion ingest --out` writes it: runs.csv and runs/<run>.csv.

    ``runs``: (name, gear, load, critical rpm); the gearbox input carries a 3rd-order resonance
    of 60 rpm peak at the critical speed (−3 dB width 120 rpm), the gearbox output a third of it
    plus a decaying shuffle oscillation at ``shuffle_hz``. ``tip_ins``: (name, gear, load,
    natural frequency Hz, damping ratio): a tip-in run (kind ``tip_in``, pedal ramp 0.2 s) at
    900 rpm whose engine-minus-output speed difference rings as that damped oscillation.
    ``extra``: (order, critical rpm) of a second resonant order at the gearbox input (40 rpm
    peak, −3 dB width 120 rpm).
    """
    lines = [
        "run,file,start_s,end_s,gear,load,throttle,start_rpm,end_rpm,pedal_mean_pct,kind,ramp_s"
    ]
    for name, gear, load, critical in runs:
        channels = {
            "flywheel": SyntheticChannel([OrderComponent(3.0, 5.0)], 0.05),
            "gearbox_input": SyntheticChannel(
                [OrderComponent(3.0, 60.0, critical, 120.0)]
                + ([OrderComponent(extra[0], 40.0, extra[1], 120.0)] if extra else []),
                0.1,
            ),
            "gearbox_output": SyntheticChannel(
                [OrderComponent(3.0, 20.0, critical, 120.0)], 0.05, 1.0 / 3.0
            ),
        }
        run = swept_run(channels, 650.0, 1500.0, 8.0, 1024.0, "flywheel", seed=len(lines))
        t = run.time_s
        shuffle = 2.0 * np.exp(-0.5 * t) * np.sin(2 * np.pi * shuffle_hz * t)
        columns = {f"{k} [rpm]": v for k, v in run.speeds_rpm.items()}
        columns["gearbox_output [rpm]"] = columns["gearbox_output [rpm]"] + shuffle
        write_sampled_csv(folder / "runs" / f"{name}.csv", t, columns)
        lines.append(f"{name},log.mcap,0,8,{gear},{load},wot,650,1500,100,run_up,")
    rng = np.random.default_rng(7)
    for name, gear, load, f_n, zeta in tip_ins:
        t = np.arange(0.0, 2.5, 1.0 / 1024.0)
        w_n = 2 * np.pi * f_n
        ring = np.where(
            t > 0.2,
            6.0 * np.exp(-zeta * w_n * (t - 0.2)) * np.sin(w_n * np.sqrt(1 - zeta**2) * (t - 0.2)),
            0.0,
        )
        output = 300.0 + 20.0 * t
        engine = 3.0 * output + ring + rng.normal(0.0, 0.2, len(t))
        columns = {"flywheel [rpm]": engine, "gearbox_output [rpm]": output}
        write_sampled_csv(folder / "runs" / f"{name}.csv", t, columns)
        lines.append(f"{name},log.mcap,0,2.5,{gear},{load},wot,900,950,100,tip_in,0.2")
    (folder / "runs.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


@pytest.fixture(scope="session")
def dask_address(tmp_path_factory):
    """A two-process dask LocalCluster on 127.0.0.1 for the session; its address."""
    import os

    os.environ["DASK_TEMPORARY_DIRECTORY"] = str(tmp_path_factory.mktemp("dask"))
    from torsion.calib.executor import local_cluster

    cluster = local_cluster(2, dashboard=False)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
