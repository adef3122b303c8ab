"""Commands of the model package: ``params``, ``modes``, ``campbell``, ``response``.

Only argparse is imported at module level; numpy, scipy and matplotlib are imported by the
command functions, so ``torsion --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys

from .values import quantity, throttle


def add_model_options(parser: argparse.ArgumentParser, gear: bool = True) -> None:
    """Options every model command takes: which parameter set, overrides, gear and load."""
    group = parser.add_argument_group("model")
    source = group.add_mutually_exclusive_group()
    source.add_argument(
        "--preset", default=None, help="preset parameter set (default heavy_truck_6x4)"
    )
    source.add_argument(
        "--params",
        metavar="FILE",
        help="a parameter TOML: a complete set, or values layered over the preset",
    )
    group.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help='override one value, e.g. --set damper.main_stiffness="330 Nm/deg" (repeatable)',
    )
    if gear:
        group.add_argument("--gear", default="10", help="gear 1-16, or 'all' (default 10)")
        group.add_argument(
            "--load", default="full", help="empty | full | mass in kg (default full); 'all' = both"
        )


def add_operating_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("operating point")
    group.add_argument(
        "--rpm",
        type=quantity("rpm", positive=True),
        default=1000.0,
        help="engine speed of the linearization [rpm] (default 1000)",
    )
    group.add_argument(
        "--throttle",
        type=throttle,
        default=1.0,
        help="throttle 0-1, wot, pot or a percentage: mean torque = throttle x full-load torque "
        "(default 1)",
    )
    group.add_argument(
        "--torque",
        type=quantity("N*m"),
        default=None,
        help="mean torque through the clutch [N m] (overrides --throttle)",
    )
    group.add_argument(
        "--damper-amplitude",
        type=quantity("deg", positive=True),
        default=1.9,
        metavar="DEG",
        help="twist amplitude at which the damper hysteresis becomes a loss factor "
        "[deg] (default 1.9, the study's resonance)",
    )


def _add_sweep_options(p: argparse.ArgumentParser, rpm_step: float) -> None:
    """The options of a sweep over engine speed (campbell, response)."""
    p.add_argument(
        "--throttle", type=throttle, default=1.0, help="throttle 0-1, wot or pot (default 1)"
    )
    p.add_argument(
        "--rpm-range", default="600:2200", help="LO:HI engine speed [rpm] (default 600:2200)"
    )
    p.add_argument(
        "--rpm-step",
        type=quantity("rpm", positive=True),
        default=rpm_step,
        help=f"engine speed step [rpm] (default {rpm_step:g})",
    )
    p.add_argument("--orders", default="3,6,9", help="engine orders (default 3,6,9)")


def register(subparsers) -> None:
    p = subparsers.add_parser("params", help="list every parameter with value, unit and source")
    add_model_options(p, gear=False)
    p.add_argument(
        "--load",
        default=None,
        help="empty | full | mass in kg (default: the set's own vehicle.mass)",
    )
    p.add_argument("--json", metavar="FILE", help="write the list as JSON")
    p.set_defaults(func=cmd_params)

    p = subparsers.add_parser(
        "modes",
        help="natural frequencies, mode kinds, strain energy and shapes of the linear model",
    )
    add_model_options(p)
    add_operating_options(p)
    p.add_argument("--json", metavar="FILE", help="write modes (energy, shape) as JSON")
    p.set_defaults(func=cmd_modes)

    p = subparsers.add_parser("campbell", help="natural frequencies vs engine speed, with orders")
    add_model_options(p)
    _add_sweep_options(p, rpm_step=10.0)
    p.add_argument("--json", metavar="FILE", help="write the Campbell data and crossings as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw the Campbell diagram")
    p.set_defaults(func=cmd_campbell)

    _register_simulate(subparsers)

    p = subparsers.add_parser(
        "response", help="steady-state forced response to engine orders vs engine speed"
    )
    add_model_options(p)
    _add_sweep_options(p, rpm_step=5.0)
    p.add_argument("--json", metavar="FILE", help="write the response curves and peaks as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw the order responses")
    p.set_defaults(func=cmd_response)


# ---- helpers ----------------------------------------------------------------------------------


def _register_simulate(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="nonlinear run-up (or steady / tip-in) simulation of the 16-DOF model"
    )
    add_model_options(p)
    p.add_argument("--throttle", type=throttle, default="wot", help="wot | pot | 0-1 (default wot)")
    p.add_argument(
        "--scenario",
        default="run_up",
        choices=["run_up", "steady", "tip_in_out"],
        help="run_up (default), steady (governor holds --start-rpm), tip_in_out",
    )
    p.add_argument(
        "--start-rpm",
        type=quantity("rpm", positive=True),
        default=None,
        help="engine speed at the start [rpm] (default: creep speed, 650)",
    )
    p.add_argument(
        "--end-rpm",
        type=quantity("rpm", positive=True),
        default=2000.0,
        help="run-up end speed [rpm] (default 2000)",
    )
    p.add_argument(
        "--end-time",
        type=quantity("s", positive=True),
        default=20.0,
        help="longest simulated time [s] (default 20)",
    )
    p.add_argument(
        "--ramp",
        type=quantity("s", non_negative=True),
        default=None,
        help="throttle ramp time [s] (default 1.5 for a run-up, 0.1 for a tip-in: a pedal "
        "stab that rings the shuffle, as in a tip-in test)",
    )
    p.add_argument(
        "--delay",
        type=quantity("s", non_negative=True),
        default=0.0,
        help="run-up: steady creep before the throttle ramp starts [s] (default 0; "
        "torsion calibrate names the delay its predictions used)",
    )
    p.add_argument(
        "--rate",
        type=quantity("Hz", positive=True),
        default=5120.0,
        help="output sample rate [Hz] (default 5120)",
    )
    p.add_argument(
        "--step",
        type=quantity("s", positive=True),
        default=None,
        help="RK4 step [s] (default: from the highest natural frequency, on the 51.2 kHz grid: "
        "1/25600 s for the study's truck)",
    )
    p.add_argument(
        "--pressure-table",
        metavar="CSV",
        help="measured cylinder pressure vs crank angle per speed and load instead of the Wiebe "
        "model (layout: torsion.model.engine.load_pressure_table)",
    )
    p.add_argument(
        "--pulses",
        action="store_true",
        help="also write magnetic-pickup pulse trains at the step rate (51.2 kHz)",
    )
    p.add_argument(
        "--sensors",
        metavar="TOML",
        help="with --pulses: the wheels and pickups, as a manifest's [[sensors]] tables (teeth, "
        "missing, pitch_error_deg, noise_v, dropouts_s …; the schema: torsion.sensors); default "
        "the "
        "truck's wheels (132/60/128/128/128 teeth, no errors)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="output: .csv (time [s], <place> [rpm]) or .mcap (the test-log format)",
    )
    p.add_argument("--rrd", metavar="FILE", help="also write a rerun recording of the run")
    p.set_defaults(func=cmd_simulate)


def _parameters(args, load=None):
    from torsion.cli.notices import notices_of
    from torsion.model.params import load_parameters

    params = load_parameters(args.preset, args.params, args.overrides, load)
    notices_of(args).extend(params.implausible())
    return params


def _gears(args, params) -> list[int]:
    from torsion.model.errors import ParameterError

    if str(args.gear).lower() == "all":
        return list(range(1, params.gear_count + 1))
    try:
        gear = int(args.gear)
    except ValueError:
        raise ParameterError(f"--gear {args.gear!r}: expected a gear number or 'all'") from None
    try:
        params.gear_index(gear)
    except ParameterError as exc:
        raise ParameterError(f"--gear {args.gear}: {exc}") from None
    return [gear]


def _loads(args) -> list[str]:
    return ["full", "empty"] if str(args.load).lower() == "all" else [args.load]


def _orders(text: str) -> list[float]:
    from torsion.model.errors import ParameterError

    try:
        orders = [float(o) for o in text.split(",") if o.strip()]
    except ValueError:
        raise ParameterError(f"--orders {text!r}: expected numbers like 3,6,9") from None
    if not orders or any(o <= 0 for o in orders):
        raise ParameterError(f"--orders {text!r}: expected positive orders")
    return orders


def _rpm_grid(text: str, step: float):
    import numpy as np

    from torsion.model.errors import ParameterError

    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ParameterError(
            f"--rpm-range {text!r}: expected LO:HI in rpm, e.g. 600:2200"
        ) from None
    if not (0 < lo < hi) or step <= 0:
        raise ParameterError(
            f"--rpm-range {text!r} / --rpm-step {step}: need 0 < LO < HI, step > 0"
        )
    return np.arange(lo, hi + 1e-9, step)


def _one_case(args, command: str):
    """The parameter set at the one gear and load a single-case command takes."""
    from torsion.model.errors import ParameterError

    base = _parameters(args)
    gears = _gears(args, base)
    if len(gears) != 1 or len(_loads(args)) != 1:
        raise ParameterError(f"{command} takes one gear and one load")
    return base.with_load(args.load), gears[0]


def _op(train, args):
    import math

    from torsion.model.linear import RPM

    if not 0.0 <= args.throttle <= 1.0:
        from torsion.model.errors import ParameterError

        raise ParameterError(f"--throttle {args.throttle}: expected 0-1")
    op = train.operating_point(
        args.rpm * RPM, args.throttle, args.torque, math.radians(args.damper_amplitude)
    )
    from torsion.cli.guards import clutch_capacity_warning
    from torsion.cli.notices import notices_of

    warning = clutch_capacity_warning(train.params, op.torque)
    if warning:
        notices_of(args).add(warning)  # printed after the command (torsion.cli.notices)
    return op


def _say(text: str = "") -> None:
    print(text)


# ---- commands ---------------------------------------------------------------------------------
def cmd_params(args) -> int:
    from torsion.fileio import write_json

    params = _parameters(args, args.load)
    rows = params.rows()
    width = max(len(r["key"]) for r in rows)
    _say(f"parameter set {params.meta.get('name', params.origin)} ({len(rows)} values)")
    for r in rows:
        value = r["value"]
        text = ", ".join(f"{v:g}" for v in value) if isinstance(value, list) else f"{value:g}"
        if isinstance(value, list):
            text = f"[{text}]"
        unit = r["unit"]
        note = f"assumed: {r['assumption']}" if r["assumption"] else r["source"]
        _say(
            f"{r['key']:<{width}}  {text} {unit}".rstrip()
            + _si_text(r)
            + f"  [{_prior_text(r)}]   # {r['meaning']} ({note})"
        )
    if args.json:
        write_json(args.json, {"parameter_set": params.meta.get("name"), "parameters": rows})
        _say(f"wrote {args.json}")
    return 0


def _si_text(row) -> str:
    """`` (SI 21720 N*m/rad)`` when the value is written in another unit than SI."""
    from torsion.display import number

    si, si_unit = row.get("si_value"), row.get("si_unit") or ""
    value = row["value"]
    if isinstance(si, list) or si is None or row["unit"] in ("", si_unit):
        return ""
    if isinstance(value, int | float) and float(value) == float(si):
        return ""  # the same value: only the unit's spelling differs (kg m^2, kg*m^2)
    return f" (SI {number(si)} {si_unit})".rstrip()


def _prior_text(row) -> str:
    """The prior of a row: ``sd 5 % catalogue``, ``exact``, or ``sd not stated``."""
    import math

    sd, basis = row["sd"], row["sd_basis"]
    if not math.isfinite(sd):
        return "sd not stated"
    if sd == 0:
        return "exact" if basis in ("", "exact") else f"sd 0 {basis}"
    return f"sd {100 * sd:.3g} % {basis}".rstrip()


def cmd_modes(args) -> int:
    from torsion.fileio import write_json
    from torsion.model.powertrain import Powertrain

    base = _parameters(args)
    gears = _gears(args, base)
    loads = _loads(args)
    results = []
    for load in loads:
        train = Powertrain(base.with_load(load))
        for gear in gears:
            results.append((load, gear, train.vehicle_mass(), train.modes(gear, _op(train, args))))
    if len(results) == 1:
        _print_modes(*results[0])
        payload = _modes_payload(results[0])
    else:
        _print_gear_table(results)
        payload = {"cases": [_modes_payload(r) for r in results]}
    if args.json:
        write_json(args.json, payload)
        _say(f"wrote {args.json}")
    return 0


def _modes_payload(item) -> dict:
    load, gear, mass, result = item
    data = result.to_dict()
    return {
        "gear": gear,
        "load": load,
        "load_kg": mass,
        **{k: v for k, v in data.items() if k != "gear"},
    }


def _load_text(load, mass: float) -> str:
    """``full (48400 kg)``, or ``48400 kg`` alone for a load given as its mass."""
    try:
        same = abs(float(load) - mass) < 0.5
    except (TypeError, ValueError):
        same = False
    return f"{mass:.0f} kg" if same else f"{load} ({mass:.0f} kg)"


def _print_modes(load, gear, mass, result) -> None:
    model = result.model
    op = model.operating_point
    _say(
        f"{model.network.name}: gear {gear}, load {_load_text(load, mass)}, engine "
        f"{op.engine_speed * 60 / 6.283185307:.0f}"
        f" rpm, mean torque {op.torque:.0f} N m, vehicle {model.vehicle_speed * 3.6:.1f} km/h"
    )
    _say("states: " + "; ".join(f"{k} {v}" for k, v in model.states.items()))
    _say(f"{'mode':>4}  {'frequency':>12}  {'damping':>8}  {'kind':<12} dominant spring (share)")
    for r, f in enumerate(result.frequencies_hz):
        name, share = result.dominant_spring(r)
        dom = f"{name} ({share:.1%})" if name else "-"
        _say(
            f"{r + 1:>4}  {f:>9.2f} Hz  {result.damping_ratios[r]:>7.1%}  "
            f"{result.kinds[r]:<12} {dom}"
        )


def _print_gear_table(results) -> None:
    _say(f"{'load':<8} {'gear':>4}  {'shuffle':>10}  {'clutch mode':>12}  {'damper share':>12}")
    for load, gear, _, result in results:
        clutch = result.index_of("clutch")
        share = result.damper_share(clutch) if clutch is not None else float("nan")
        _say(
            f"{load:<8} {gear:>4}  {result.frequency_of('shuffle'):>7.2f} Hz  "
            f"{result.frequency_of('clutch'):>9.2f} Hz  {share:>12.1%}"
        )


def cmd_campbell(args) -> int:
    from torsion.model.campbell import campbell
    from torsion.model.powertrain import Powertrain

    params, gear = _one_case(args, "campbell")
    train = Powertrain(params)
    result = campbell(
        train,
        gear,
        _rpm_grid(args.rpm_range, args.rpm_step),
        _orders(args.orders),
        args.throttle,
    )
    _say(f"{train.network.name}: gear {gear}, load {_load_text(args.load, result.load_kg)}")
    _say(f"{'order':<26} {'mode':>4}  {'kind':<12} {'rpm':>7}  {'frequency':>10}")
    for c in result.crossings:
        _say(
            f"{c['order_label']:<26} {c['mode']:>4}  {c['kind']:<12} {c['rpm']:>7.0f}  "
            f"{c['frequency_hz']:>7.2f} Hz"
        )
    return _write_outputs(args, result, "plot_campbell")


def _write_outputs(args, result, plot: str) -> int:
    """``--json`` (the result's dict) and ``--plot`` (a figure of ``reports.modal_plots``)."""
    from torsion.fileio import write_json

    if args.json:
        write_json(args.json, result.to_dict())
        _say(f"wrote {args.json}")
    if args.plot:
        from torsion.reports import modal_plots

        getattr(modal_plots, plot)(result, args.plot)
        _say(f"wrote {args.plot}")
    return 0


def cmd_response(args) -> int:
    from torsion.model.powertrain import Powertrain
    from torsion.model.response import order_response

    params, gear = _one_case(args, "response")
    train = Powertrain(params)
    result = order_response(
        train,
        gear,
        _orders(args.orders),
        _rpm_grid(args.rpm_range, args.rpm_step),
        args.throttle,
    )
    _say(
        f"{train.network.name}: gear {gear}, load {args.load}, throttle {args.throttle:.0%}; "
        "peak speed fluctuation (own shaft)"
    )
    _say(f"{'order':>5}  {'place':<16} {'critical rpm':>12}  {'frequency':>10}  {'peak':>10}")
    for p in result.peaks:
        # a maximum at an end of the range is no critical speed: the resonance lies beyond it
        edge = "  edge maximum (no resonance inside --rpm-range)" if p.get("at_edge") else ""
        _say(
            f"{p['order']:>5g}  {p['place']:<16} {p['critical_rpm']:>12.0f}  "
            f"{p['frequency_hz']:>7.2f} Hz  {p['peak_amplitude_rpm']:>6.2f} rpm{edge}"
        )
    return _write_outputs(args, result, "plot_order_response")


class _SimulationProgress:
    """Simulated time as a progress bar (torsion.progress: a bar in a terminal, a line per
    tenth of the run in a log)."""

    def __init__(self, label: str, quiet: bool = False):
        self.label, self.quiet, self.bar = label, quiet, None

    def __call__(self, t: float, t_end: float) -> None:
        if self.bar is None:
            from torsion.progress import Progress

            self.bar = Progress(self.label, total=t_end, quiet=self.quiet)
        self.bar.at(t, f"simulated {t:.2f} of {t_end:.2f} s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


TIP_IN_RAMP_S = 0.1  # a tip-in test's pedal stab (the sample campaign's tip-ins)


def _simulated_sensors(args) -> dict:
    """The sensors of ``--sensors`` by place (each location a simulated place, once), or the
    truck's wheels."""
    from torsion.model.errors import ParameterError
    from torsion.model.sensors import truck_sensors
    from torsion.sensors import load_sensors
    from torsion.vocabulary import PLACES

    if not getattr(args, "sensors", None):
        return truck_sensors()
    if not args.pulses:
        raise ParameterError("--sensors describes pulse wheels: give it with --pulses")
    by_place = {}
    for sensor in load_sensors(args.sensors).values():
        if sensor.location not in PLACES:
            raise ParameterError(
                f"{args.sensors}: sensor {sensor.channel!r}: location {sensor.location!r} is not "
                f"a simulated place ({', '.join(PLACES)})"
            )
        if sensor.teeth is None:
            raise ParameterError(f"{args.sensors}: sensor {sensor.channel!r}: teeth not given")
        if sensor.location in by_place:
            raise ParameterError(
                f"{args.sensors}: two sensors at {sensor.location!r} "
                f"({by_place[sensor.location].channel!r}, {sensor.channel!r})"
            )
        by_place[sensor.location] = sensor
    return by_place


def cmd_simulate(args) -> int:
    from pathlib import Path

    from torsion.model.errors import ParameterError
    from torsion.model.nonlinear import Scenario, Simulator
    from torsion.workflow.virtual_test import (
        stream_simulation,
        write_simulation_csv,
        write_simulation_testlog,
    )

    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".mcap"):
        raise ParameterError(f"--out {out}: expected a .csv or .mcap file")
    if args.pulses and out.suffix.lower() != ".mcap":
        raise ParameterError("--pulses needs an .mcap output (pulse trains are 51.2 kHz channels)")
    sensors = _simulated_sensors(args)
    params, gear = _one_case(args, "simulate")
    start = args.start_rpm or float(params.value("engine.creep_speed")) * 60 / (
        2 * 3.141592653589793
    )
    tip_in = args.scenario == "tip_in_out"
    if args.delay < 0:
        raise ParameterError(f"--delay {args.delay}: expected a time >= 0 s")
    scenario = Scenario(
        kind=args.scenario,
        throttle=args.throttle,
        start_rpm=start,
        end_rpm=args.end_rpm,
        end_time_s=args.end_time,
        ramp_s=args.ramp if args.ramp is not None else TIP_IN_RAMP_S if tip_in else 1.5,
        delay_s=args.delay,
    )
    sim = Simulator(params, gear, args.step, args.pressure_table)
    progress = _SimulationProgress(
        f"simulate gear {gear}, {args.load}", getattr(args, "quiet", False)
    )
    if args.rrd:  # the recording needs the whole run in memory
        places = [p for p in sensors if p in sim.net.places]
        record = [sim.net.inertias[sim.net.places[p]].name for p in places] if args.pulses else []
        result = sim.run(scenario, rate_hz=args.rate, record_angles=record, progress=progress)
        if out.suffix.lower() == ".csv":
            write_simulation_csv(out, result)
        else:
            write_simulation_testlog(out, result, params, pulses=args.pulses, sensors=sensors)
    else:  # streamed to disk in chunks: bounded memory for any duration
        result = stream_simulation(
            out,
            sim,
            scenario,
            params,
            pulses=args.pulses,
            sensors=sensors,
            rate_hz=args.rate,
            progress=progress,
        )
    progress.close()
    balance = result.energy_balance
    _say(
        f"{sim.net.name}: gear {gear}, load {_load_text(args.load, result.load_kg)}, "
        f"throttle {scenario.throttle:.0%}: {result.status} at t = {result.time_s[-1]:.2f} s, "
        f"engine {result.place('engine_front')[-1]:.0f} rpm"
    )
    _say(
        f"step {result.step_s:.3g} s, wall time {result.wall_time_s:.2f} s; energy balance "
        f"residual {balance['relative_residual']:.1e} of the engine work "
        f"({balance['engine_work_j'] / 1e6:.3f} MJ)"
    )
    _say(f"wrote {out}")
    if args.rrd:
        from torsion.reports.recording import record_simulation

        record_simulation(result, args.rrd)
        _say(f"wrote {args.rrd}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use the torsion command")
