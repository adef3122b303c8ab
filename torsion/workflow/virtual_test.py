"""The virtual test chain's writing side: a simulated run as the files a measurement gives.

A :class:`~torsion.model.nonlinear.SimulationResult` becomes a speeds CSV (the tracking input) or
a test log in the workbench's MCAP format, with pickup pulse trains when asked. It composes the
model (the simulation, the pickup physics) and ingest (the test-log writer), so it lives above
both.
"""

from __future__ import annotations


def write_simulation_csv(path, result) -> None:
    """``time [s]``, then ``<place> [rpm]`` for the measurement places (the tracking input)."""
    import io

    import numpy as np

    from torsion.model.io import write_atomic

    speeds = result.place_speeds()
    header = ",".join(["time [s]", *[f"{p} [rpm]" for p in speeds]])
    data = np.column_stack([result.time_s, *speeds.values()])
    buffer = io.StringIO()
    np.savetxt(buffer, data, delimiter=",", header=header, comments="", fmt="%.9g")
    write_atomic(path, buffer.getvalue().encode())


def write_simulation_testlog(path, result, params, pulses: bool = False, errors=None) -> None:
    """The run in the workbench's MCAP test-log format: speeds in rpm, damper twist, throttle,
    engine torque, and with ``pulses`` the pickup voltages at the angles' rate (51.2 kHz)."""
    import numpy as np

    from torsion.ingest.testlog import write_testlog
    from torsion.ingest.types import SampledChannel, TestLog
    from torsion.model.sensors import DEFAULT_TEETH, pickup_signal

    rate = result.rate_hz
    channels = {}
    for place, speed in result.place_speeds().items():
        channels[f"{place}_speed"] = SampledChannel(
            f"{place}_speed", "rpm", 0.0, rate, speed.astype(np.float32), {"location": place}
        )
    channels["damper_twist"] = SampledChannel(
        "damper_twist", "deg", 0.0, rate, result.damper_twist_deg.astype(np.float32), {}
    )
    channels["throttle"] = SampledChannel(
        "throttle", "%", 0.0, rate, (100 * result.throttle).astype(np.float32), {}
    )
    channels["engine_torque"] = SampledChannel(
        "engine_torque", "Nm", 0.0, rate, result.engine_torque_nm.astype(np.float32), {}
    )
    if pulses:
        step_rate = result.angle_rate_hz  # 51.2 kHz, from the dense output
        names = {v: k for k, v in result.places.items()}
        for inertia, angle in result.angles_rad.items():
            place = names.get(inertia, inertia)
            teeth = DEFAULT_TEETH.get(place, 60)
            volts = pickup_signal(
                angle, step_rate, teeth, errors=(errors or {}).get(place) if errors else None
            )
            channels[place] = SampledChannel(
                place,
                "V",
                0.0,
                step_rate,
                volts.astype(np.float32),
                {"location": place, "teeth": teeth},
            )
    metadata = {
        "source": "simulation",
        "vehicle": result.metadata.get("network", ""),
        "gear": result.gear,
        "load_kg": result.load_kg,
        "throttle": result.scenario.throttle,
        "scenario": result.scenario.kind,
        "step_s": result.step_s,
        "parameter_set": params.meta.get("name", params.origin),
    }
    write_testlog(path, TestLog(source=str(path), channels=channels, metadata=metadata))
