"""The virtual test chain's writing side: a simulated run as the files a measurement gives.

A :class:`~torsion.model.nonlinear.SimulationResult` becomes a speeds CSV (the tracking input) or
a test log in the workbench's MCAP format, with pickup pulse trains when asked. It composes the
model (the simulation, the pickup physics) and ingest (the test-log writer), so it lives above
both.
"""

from __future__ import annotations

from torsion.vocabulary import PLACES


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


class _PulseStream:
    """Pickup voltages of one shaft from its angle, chunk by chunk, equal to
    :func:`~torsion.model.sensors.pickup_signal` of the whole angle record (no errors): the
    speed is its central difference, so each chunk's last sample waits for the next one."""

    def __init__(self, rate_hz: float, teeth: int):
        import numpy as np

        self.rate_hz, self.teeth = rate_hz, teeth
        self.buffer = np.zeros(0)  # [the last written sample, if any] + samples not yet written
        self.written = 0  # 1 when the buffer starts with a written sample

    def feed(self, angle, final: bool = False):
        import numpy as np

        from torsion.model.sensors import pickup_signal

        a = np.concatenate([self.buffer, np.asarray(angle, dtype=float)])
        skip = self.written
        if final:
            volts = pickup_signal(a, self.rate_hz, self.teeth) if len(a) > 1 else 0.0 * a
            self.buffer, self.written = np.zeros(0), 0
            return volts[skip:]
        if len(a) < 3:
            self.buffer = a
            return a[:0]
        volts = pickup_signal(a, self.rate_hz, self.teeth)
        self.buffer, self.written = a[-2:], 1
        return volts[skip:-1]


def stream_simulation(path, sim, scenario, params, pulses: bool = False, **run_options):
    """Run ``scenario`` on the :class:`~torsion.model.nonlinear.Simulator` ``sim`` and write
    ``path`` as the run goes: a speeds CSV (``.csv``, like :func:`write_simulation_csv`) or a
    test log (``.mcap``, like :func:`write_simulation_testlog`, with ``pulses`` the pickup
    voltages at 51.2 kHz). Memory stays bounded for any duration (chunks of about a second).
    Returns the run's summary (:meth:`Simulator.stream`). ``run_options``: ``rate_hz``,
    ``progress``, ``angle_rate_hz``."""
    from pathlib import Path

    import numpy as np

    from torsion.model.sensors import DEFAULT_TEETH

    path = Path(path)
    places = [p for p in PLACES if p in sim.net.places]
    inertia = {p: sim.net.inertias[sim.net.places[p]].name for p in places}
    rate = run_options.get("rate_hz", 5120.0) or 1.0 / sim.step_s
    angle_rate = run_options.get("angle_rate_hz", 51_200.0)
    record = [inertia[p] for p in places if p in DEFAULT_TEETH] if pulses else []
    if path.suffix.lower() == ".csv":
        from torsion.fileio import atomic_path

        with atomic_path(path) as tmp, open(tmp, "w") as handle:
            handle.write(",".join(["time [s]", *[f"{p} [rpm]" for p in places]]) + "\n")

            def sink(chunk):
                columns = [chunk.speed_rpm(inertia[p]) for p in places]
                np.savetxt(
                    handle, np.column_stack([chunk.time_s, *columns]), delimiter=",", fmt="%.9g"
                )

            summary = sim.stream(scenario, sink, record_angles=(), **run_options)
        return summary
    from torsion.ingest.testlog import TestLogWriter  # (pandas, mcap: only for a test log)

    channels = {f"{p}_speed": ("rpm", rate, 0.0, {"location": p}) for p in places}
    channels["damper_twist"] = ("deg", rate, 0.0, {})
    channels["throttle"] = ("%", rate, 0.0, {})
    channels["engine_torque"] = ("Nm", rate, 0.0, {})
    streams = {}
    names = {v: k for k, v in inertia.items()}
    for name in record:
        place = names[name]
        teeth = DEFAULT_TEETH.get(place, 60)
        channels[place] = ("V", angle_rate, 0.0, {"location": place, "teeth": teeth})
        streams[name] = (place, _PulseStream(angle_rate, teeth))
    metadata = {
        "source": "simulation",
        "vehicle": sim.net.name,
        "gear": sim.gear,
        "load_kg": sim.train.vehicle_mass(),
        "throttle": scenario.throttle,
        "scenario": scenario.kind,
        "step_s": sim.step_s,
        "parameter_set": params.meta.get("name", params.origin),
    }
    with TestLogWriter(path, metadata, channels) as writer:

        def sink(chunk):
            for p in places:
                writer.append(f"{p}_speed", chunk.speed_rpm(inertia[p]))
            writer.append("damper_twist", np.degrees(chunk.column(3)))
            writer.append("throttle", 100 * chunk.column(0))
            writer.append("engine_torque", chunk.column(1))
            for name, angle in chunk.angles_rad.items():
                place, stream = streams[name]
                writer.append(place, stream.feed(angle))

        summary = sim.stream(scenario, sink, record_angles=record, **run_options)
        for place, stream in streams.values():
            writer.append(place, stream.feed(np.zeros(0), final=True))
    return summary
