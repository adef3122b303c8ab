"""The virtual test chain's writing side: a simulated run as the files a measurement gives.

A :class:`~torsion.model.nonlinear.SimulationResult` becomes a speeds CSV (the tracking input) or
a test log in the workbench's MCAP format, with pickup pulse trains when asked. It composes the
model (the simulation, the pickup physics) and ingest (the test-log writer), so it lives above
both.
"""

from __future__ import annotations

from torsion.vocabulary import PLACES, rpm_from_rad_s

SIMULATION_DIGITS = 9  # a simulated speed's significant digits in a CSV (its solver tolerance)


def write_simulation_csv(path, result) -> None:
    """``time [s]``, then ``<place> [rpm]`` for the measurement places (the tracking input)."""
    from torsion.ingest.folder import write_speed_csv

    speeds = result.place_speeds()
    columns = {f"{p} [rpm]": v for p, v in speeds.items()}
    write_speed_csv(path, result.time_s, columns, digits=SIMULATION_DIGITS)


def period_mean_speed_rpm(time_s, angle_rad, angle_rate_hz: float, period_s: float, start=0):
    """Mean speed (rpm) over the output period centred on each of ``time_s``, from the angle.

    ``angle_rad[j]`` is the angle at ``(start + j) / angle_rate_hz``. The speed channel of a
    test log is what a counter over one output period (or a data logger's anti-alias filter)
    records, ``(θ(t + T/2) − θ(t − T/2)) / T``, not the instantaneous speed at ``t``: point
    samples fold every vibration above the output Nyquist frequency back into the band (the
    gear-mesh orders of the shafts behind the gearbox, 1-3 kHz, land on the engine orders: the
    3rd order of the gearbox output in 6th gear comes out 2.6 % high at 2048 Hz). The mean over
    ``T`` has its zeros at the multiples of the output rate, where the aliases come from, and
    keeps a frequency ``f`` by ``sin(π f T) / (π f T)`` (0.2 % at 65 Hz and 2048 Hz). Windows
    reaching past the recorded angle are cut to it.
    """
    import numpy as np

    angle = np.asarray(angle_rad, dtype=float)
    t_angle0 = start / angle_rate_hz
    t_angle1 = (start + len(angle) - 1) / angle_rate_hz
    t = np.asarray(time_s, dtype=float)
    lo = np.clip(t - 0.5 * period_s, t_angle0, t_angle1)
    hi = np.clip(t + 0.5 * period_s, t_angle0, t_angle1)
    grid = t_angle0 + np.arange(len(angle)) / angle_rate_hz
    span = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        omega = (np.interp(hi, grid, angle) - np.interp(lo, grid, angle)) / span
    if np.any(span <= 0):  # no angle around: the nearest slope of the record
        slope = np.gradient(angle, 1.0 / angle_rate_hz) if len(angle) > 1 else np.zeros(1)
        omega = np.where(span > 0, omega, np.interp(t, grid, slope))
    return rpm_from_rad_s(omega)


class _MeanSpeedStream:
    """:func:`period_mean_speed_rpm` chunk by chunk: an output sample waits until the angle
    covers its period; what is left is written at the end with the window cut to the record."""

    def __init__(self, angle_rate_hz: float, period_s: float):
        import numpy as np

        self.rate, self.period = angle_rate_hz, period_s
        self.angle, self.start = np.zeros(0), 0  # angle samples kept, index of the first
        self.pending = np.zeros(0)  # output times not yet written
        self.last = -np.inf  # the last output time written

    def feed(self, time_s, angle, angle_start: int, final: bool = False):
        import numpy as np

        if len(angle):
            if not len(self.angle):
                self.start = int(angle_start)
            self.angle = np.concatenate([self.angle, np.asarray(angle, dtype=float)])
        self.pending = np.concatenate([self.pending, np.asarray(time_s, dtype=float)])
        if not len(self.angle):
            return np.zeros(0) if not final else np.full(len(self.pending), np.nan)
        t_end = (self.start + len(self.angle) - 1) / self.rate
        ready = (
            len(self.pending)
            if final
            else int(np.searchsorted(self.pending + 0.5 * self.period, t_end, side="right"))
        )
        out = period_mean_speed_rpm(
            self.pending[:ready], self.angle, self.rate, self.period, self.start
        )
        if ready:
            self.last = float(self.pending[ready - 1])
        self.pending = self.pending[ready:]
        # keep the angle the next windows need (one sample before the earliest of them; a
        # later output time's window starts after the last written one's)
        first_needed = (self.pending[0] if len(self.pending) else self.last) - 0.5 * self.period
        if not np.isfinite(first_needed):
            return out
        drop = max(0, min(len(self.angle) - 2, int(first_needed * self.rate) - self.start - 1))
        self.angle, self.start = self.angle[drop:], self.start + drop
        return out


def write_simulation_testlog(
    path, result, params, pulses: bool = False, errors=None, sensors=None
) -> None:
    """The run in the workbench's MCAP test-log format: speeds in rpm, damper twist, throttle,
    engine torque, and with ``pulses`` the pickup voltages at the angles' rate (51.2 kHz).

    ``sensors`` (place -> :class:`torsion.sensors.Sensor`, default the truck's wheels,
    :func:`~torsion.model.sensors.truck_sensors`) say which wheel each place carries and what
    its pickup adds (pitch error, noise, dropouts); ``errors`` (place -> ``PickupErrors``)
    overrides a sensor's errors.

    A speed channel is the mean over each output period (:func:`period_mean_speed_rpm`) where
    the run recorded that shaft's angle, the instantaneous speed otherwise."""
    import numpy as np

    from torsion.ingest.testlog import write_testlog
    from torsion.ingest.types import SampledChannel, TestLog
    from torsion.model.sensors import SensorPickup, pickup_signal, truck_sensors

    sensors = truck_sensors() if sensors is None else sensors
    rate = result.rate_hz
    channels = {}
    for place, speed in result.place_speeds().items():
        inertia = result.places.get(place, place)
        if inertia in result.angles_rad and len(result.angles_rad[inertia]) > 1:
            speed = period_mean_speed_rpm(
                result.time_s, result.angles_rad[inertia], result.angle_rate_hz, 1.0 / rate
            )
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
            sensor = sensors.get(place)
            if sensor is None:
                continue
            if errors and place in errors:
                volts = pickup_signal(
                    angle, step_rate, sensor.teeth, errors=errors[place], missing=sensor.missing
                )
            else:
                volts = SensorPickup(sensor).signal(angle, step_rate)
            channels[sensor.channel] = SampledChannel(
                sensor.channel, "V", 0.0, step_rate, volts.astype(np.float32), _pulse_meta(sensor)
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


def _pulse_meta(sensor) -> dict:
    """A simulated pulse channel's sensor metadata: the schema's ingest keys and the errors
    that were simulated (``simulated_*``: the truth a test of the ingest compares with)."""
    meta = {**sensor.meta(), "sensor": "magnetic pickup (simulated)"}
    for key in ("pitch_error_deg", "noise_v", "dropouts_s", "amplitude_v", "runout", "seed"):
        value = getattr(sensor, key)
        meta[f"simulated_{key}"] = list(value) if isinstance(value, tuple) else value
    return meta


class _PulseStream:
    """Pickup voltages of one shaft from its angle, chunk by chunk, equal to
    :class:`~torsion.model.sensors.SensorPickup` of the whole angle record (the same wheel
    errors; the noise continued): the speed is its central difference, so each chunk's last
    sample waits for the next one."""

    def __init__(self, rate_hz: float, sensor):
        import numpy as np

        from torsion.model.sensors import SensorPickup
        from torsion.sensors import Sensor

        if isinstance(sensor, int):  # a bare wheel of that many teeth, no errors
            sensor = Sensor(channel="", location="", teeth=sensor)
        self.rate_hz, self.pickup = rate_hz, SensorPickup(sensor)
        self.samples = 0  # samples written: the next chunk's start time
        self.buffer = np.zeros(0)  # [the last written sample, if any] + samples not yet written
        self.written = 0  # 1 when the buffer starts with a written sample

    def feed(self, angle, final: bool = False):
        import numpy as np

        a = np.concatenate([self.buffer, np.asarray(angle, dtype=float)])
        skip = self.written
        start_s = (self.samples - skip) / self.rate_hz
        if final:
            volts = self.pickup.signal(a, self.rate_hz, start_s) if len(a) > 1 else 0.0 * a
            self.buffer, self.written = np.zeros(0), 0
            self.samples += len(volts) - skip
            return volts[skip:]
        if len(a) < 3:
            self.buffer = a
            return a[:0]
        volts = self.pickup.signal(a, self.rate_hz, start_s)
        self.buffer, self.written = a[-2:], 1
        self.samples += len(volts) - 1 - skip
        return volts[skip:-1]


def _stream_channels(inertia: dict, rate: float, angle_rate: float, sensors: dict):
    """The streamed test log's channels (name -> unit, rate, start, meta) and the pulse streams
    (inertia -> (channel, :class:`_PulseStream`)) of the places ``inertia`` (place -> inertia)
    that carry a sensor."""
    channels = {f"{p}_speed": ("rpm", rate, 0.0, {"location": p}) for p in inertia}
    channels["damper_twist"] = ("deg", rate, 0.0, {})
    channels["throttle"] = ("%", rate, 0.0, {})
    channels["engine_torque"] = ("Nm", rate, 0.0, {})
    streams = {}
    for place, name in inertia.items():
        sensor = sensors.get(place)
        if sensor is None:
            continue
        channels[sensor.channel] = ("V", angle_rate, 0.0, _pulse_meta(sensor))
        streams[name] = (sensor.channel, _PulseStream(angle_rate, sensor))
    return channels, streams


def stream_simulation(
    path, sim, scenario, params, pulses: bool = False, sensors=None, **run_options
):
    """Run ``scenario`` on the :class:`~torsion.model.nonlinear.Simulator` ``sim`` and write
    ``path`` as the run goes: a speeds CSV (``.csv``, like :func:`write_simulation_csv`) or a
    test log (``.mcap``, like :func:`write_simulation_testlog`, with ``pulses`` the pickup
    voltages at 51.2 kHz of ``sensors``, place -> :class:`torsion.sensors.Sensor`, default the
    truck's wheels). Memory stays bounded for any duration (chunks of about a second).
    Returns the run's summary (:meth:`Simulator.stream`). ``run_options``: ``rate_hz``,
    ``progress``, ``angle_rate_hz``."""
    from pathlib import Path

    import numpy as np

    from torsion.model.sensors import truck_sensors

    sensors = truck_sensors() if sensors is None else sensors
    path = Path(path)
    places = [p for p in PLACES if p in sim.net.places]
    inertia = {p: sim.net.inertias[sim.net.places[p]].name for p in places}
    rate = run_options.get("rate_hz", 5120.0) or 1.0 / sim.step_s
    angle_rate = run_options.get("angle_rate_hz", 51_200.0)
    if path.suffix.lower() == ".csv":
        from torsion.ingest.folder import open_speed_csv

        names = [f"{p} [rpm]" for p in places]
        with open_speed_csv(path, names, digits=SIMULATION_DIGITS) as write:

            def sink(chunk):
                write(chunk.time_s, [chunk.speed_rpm(inertia[p]) for p in places])

            summary = sim.stream(scenario, sink, record_angles=(), **run_options)
        return summary
    from torsion.ingest.testlog import TestLogWriter  # (pandas, mcap: only for a test log)

    # every place's angle: its speed channel is the mean over each output period (see
    # period_mean_speed_rpm), and with ``pulses`` the pickups' voltages come from it
    record = [inertia[p] for p in places]
    means = {inertia[p]: _MeanSpeedStream(angle_rate, 1.0 / rate) for p in places}

    channels, streams = _stream_channels(inertia, rate, angle_rate, sensors if pulses else {})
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
                angle = chunk.angles_rad.get(inertia[p], np.zeros(0))
                speed = means[inertia[p]].feed(chunk.time_s, angle, chunk.angle_start)
                writer.append(f"{p}_speed", speed)
            writer.append("damper_twist", np.degrees(chunk.column(3)))
            writer.append("throttle", 100 * chunk.column(0))
            writer.append("engine_torque", chunk.column(1))
            for name, angle in chunk.angles_rad.items():
                if name in streams:
                    place, stream = streams[name]
                    writer.append(place, stream.feed(angle))

        summary = sim.stream(scenario, sink, record_angles=record, **run_options)
        for p in places:
            writer.append(f"{p}_speed", means[inertia[p]].feed((), (), 0, final=True))
        for place, stream in streams.values():
            writer.append(place, stream.feed(np.zeros(0), final=True))
    return summary
