"""``torsion optimize clutch``: the command of :mod:`torsion.calib.design` (parse, call down,
write and print the results). The help is written from :mod:`calib.design_defaults`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from torsion.calib import design_defaults as D
from torsion.calib.errors import CalibrationError


def add_clutch_parser(designs, add_model_options):
    """The ``clutch`` subparser (its run options are added by the caller)."""
    c = designs.add_parser(
        "clutch",
        help="clutch damper design ranked by the verified nonlinear run-up",
        description=(
            "Minimise the gearbox-input 3rd-order peak of the simulated WOT run-up (tracked as "
            "a measurement is) over clutch damper parameters, searching Gaussian-process "
            "emulators of the nonlinear runs with simulated annealing, a genetic algorithm and "
            "a particle swarm and verifying every candidate by a nonlinear run; constraints: "
            "damper stop contact, clutch slip, end-stop torque between the engine's maximum "
            "and the clutch capacity. The reported best is always a simulated value; one whose "
            f"emulated and simulated peaks differ by more than {100 * D.TOLERANCE:g} % is "
            "marked unverified."
        ),
    )
    add_model_options(c, gear=True)
    _add_design_space(c)
    _add_search_options(c)
    c.add_argument(
        "--out", metavar="DIR", help="write optimization.json, designs.csv, figures, parameters"
    )
    return c


def _add_design_space(c) -> None:
    """What is designed for: the cases, the variables and their bounds, the constraints and
    the fleet."""
    c.add_argument(
        "--throttle", default="wot", help="wot (default), pot or a throttle 0-1 of the run-up"
    )
    c.add_argument(
        "--case",
        action="append",
        default=[],
        metavar="GEAR:LOAD[:THROTTLE[:WEIGHT]]",
        help="a design case (repeatable; replaces --gear/--load/--throttle), e.g. 10:full:wot",
    )
    c.add_argument(
        "--aggregate",
        default=D.AGGREGATES[0],
        choices=D.AGGREGATES,
        help=f"over several cases: the {D.AGGREGATES[0]} case (default) or the weighted mean",
    )
    c.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="KEY[=LO:HI UNIT]",
        help=f"a design variable (repeatable; default {', '.join(D.DESIGN_KEYS)}); default "
        f"bounds {D.defaults_text()}, any other parameter ± {D.PLAUSIBLE_SD:g} prior sd "
        f"(at least ± {100 * D.PLAUSIBLE_MIN:g} %%)",
    )
    c.add_argument(
        "--bounds",
        action="append",
        default=[],
        metavar="KEY=LO:HI [UNIT]",
        help="bounds of a design variable, e.g. 'damper.main_stiffness=250:450 Nm/deg'",
    )
    c.add_argument(
        "--constraints",
        default=",".join(D.CONSTRAINTS),
        help=f"constraints, comma-separated, or none (default {','.join(D.CONSTRAINTS)})",
    )
    c.add_argument(
        "--fleet",
        type=int,
        default=0,
        metavar="N",
        help="design for N trucks drawn from the priors (default 0: the nominal truck)",
    )
    c.add_argument(
        "--fleet-statistic",
        default=D.STATISTICS[0],
        choices=D.STATISTICS,
        help=f"the fleet's peak: {D.STATISTICS[0]} (default) or 90th percentile",
    )


def _add_search_options(c) -> None:
    """How the design is searched and verified, and what is drawn."""
    c.add_argument(
        "--method",
        default="all",
        choices=("all", *D.DESIGN_METHODS),
        help="optimiser(s) on the emulators (default all three, the best candidate simulated)",
    )
    c.add_argument(
        "--rounds", type=int, default=D.ROUNDS, help=f"search rounds (default {D.ROUNDS})"
    )
    c.add_argument(
        "--initial",
        type=int,
        default=0,
        help="Latin-hypercube designs first (default 4 per variable + 4)",
    )
    c.add_argument(
        "--tolerance",
        type=float,
        default=D.TOLERANCE,
        help=f"emulated against simulated peak, relative (default {D.TOLERANCE:g})",
    )
    c.add_argument(
        "--end-rpm",
        type=float,
        default=D.END_RPM,
        help=f"end of the run-up (default {D.END_RPM:g} rpm, the study's)",
    )
    c.add_argument(
        "--pareto",
        type=int,
        default=D.PARETO,
        help=f"trade-off designs of peak against clutch RMS (default {D.PARETO})",
    )
    c.add_argument(
        "--map",
        type=int,
        default=0,
        metavar="N",
        help="also simulate an N x N map of the peak over the first two variables",
    )


def parse_cases(args) -> tuple:
    from torsion.calib.targets import parse_throttle

    if not args.case:
        try:
            gear = int(args.gear)
        except ValueError:
            raise CalibrationError(f"--gear {args.gear!r}: expected one gear number") from None
        return ((gear, args.load, parse_throttle(args.throttle, "--throttle"), 1.0),)
    out = []
    for text in args.case:
        parts = text.split(":")
        try:
            gear = int(parts[0])
            weight = float(parts[3]) if len(parts) > 3 else 1.0
        except (ValueError, IndexError):
            raise CalibrationError(
                f"--case {text!r}: expected GEAR:LOAD[:THROTTLE[:WEIGHT]], e.g. 10:full:wot"
            ) from None
        if len(parts) < 2 or len(parts) > 4:
            raise CalibrationError(f"--case {text!r}: expected GEAR:LOAD[:THROTTLE[:WEIGHT]]")
        throttle = parse_throttle(parts[2], "--case") if len(parts) > 2 else 1.0
        out.append((gear, parts[1], throttle, weight))
    return tuple(out)


def optimize_clutch_command(args) -> int:
    from torsion.calib.campaign import Reporter
    from torsion.calib.design import DesignSettings, optimize_clutch, peak_map
    from torsion.calib.executor import make_executor
    from torsion.cli.notices import notices_of
    from torsion.model.params import load_parameters

    base = load_parameters(args.preset, args.params, args.overrides)
    notices_of(args).extend(base.implausible())
    constraints = tuple(
        c.strip() for c in args.constraints.split(",") if c.strip() and c.strip() != "none"
    )
    methods = D.DESIGN_METHODS if args.method == "all" else (args.method,)
    report = Reporter(args.quiet, prefix="optimize clutch")
    settings = DesignSettings(
        cases=parse_cases(args),
        aggregate=args.aggregate,
        vary=tuple(args.vary),
        bounds=tuple(args.bounds),
        constraints=constraints,
        fleet=args.fleet,
        statistic=args.fleet_statistic,
        methods=tuple(methods),
        seed=args.seed,
        population=args.population,
        iterations=args.iterations or D.ITERATIONS,
        initial=args.initial,
        rounds=args.rounds,
        tolerance=args.tolerance,
        end_rpm=args.end_rpm,
        pareto=args.pareto,
    )
    executor = make_executor(args.executor, args.workers)
    try:
        result = optimize_clutch(base, settings, executor, report)
        problem = result.pop("problem")
        if args.map:
            report(f"simulating the {args.map} x {args.map} map of the peak")
            result["map"] = peak_map(problem, args.map)
    finally:
        executor.close()
    calibrated = result.pop("calibrated")
    print_design(result)
    if args.out:
        write_design(Path(args.out), result, calibrated, base)
    return 0


def write_design(out: Path, result: dict, calibrated, base) -> None:
    """optimization.json, designs.csv, pareto.png (and map.png), report.html, parameters.toml."""
    from torsion.calib.output import write_parameters, write_table
    from torsion.fileio import write_atomic, write_json
    from torsion.reports.design_plots import figure_png, map_figure, pareto_figure
    from torsion.reports.design_report import write_design_report

    write_json(out / "optimization.json", result)
    names = list(result["parameters"])
    units = [result["parameters"][n]["display"]["unit"] for n in names]
    columns = [f"{n} [{u}]" if u else n for n, u in zip(names, units, strict=True)]
    rows = []
    for p in result["points"]:
        row = {"source": p["source"], "round": p["round"]}
        row.update(dict(zip(columns, p["display"], strict=True)))
        row.update(
            {
                "peak_rpm": p["peak_rpm"],
                "predicted_peak_rpm": p["predicted_peak_rpm"],
                "clutch_relative_rms_rpm": p["clutch_relative_rms_rpm"],
                "damper_twist_deg": p["damper_twist_deg"],
                **{f"margin_{k}": v for k, v in p["margins"].items()},
                "feasible": p["feasible"],
            }
        )
        rows.append(row)
    write_table(out, "designs", rows, list(rows[0]), parquet=False)
    figures = {
        "pareto.png": (
            "Every simulated design: the gearbox-input peak against the clutch relative speed "
            "RMS (colour: the largest damper twist), the Pareto front joined",
            figure_png(pareto_figure(result)),
        )
    }
    if "map" in result:
        figures["map.png"] = (
            "The simulated peak over the first two variables, the constraints' boundaries "
            "(hatched: infeasible): a bound or the mechanism limits the cut",
            figure_png(map_figure(result["map"], result)),
        )
    for name, (_caption, png) in figures.items():
        write_atomic(out / name, png)
    write_design_report(out / "report.html", result, dict(figures.values()))
    written = ["optimization.json", "designs.csv", *figures, "report.html"]
    write_parameters(
        out / "parameters.toml",
        calibrated,
        ["Clutch damper designed by torsion optimize clutch (verified nonlinear run-ups)."],
        base,
    )
    print(f"wrote {', '.join(str(out / w) for w in [*written, 'parameters.toml'])}")


def _row(label, before, after, unit, digits=2, change=True):
    def fmt(v):
        return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"

    text = ""
    if change and before and after and math.isfinite(before) and math.isfinite(after):
        text = f"{100.0 * (after - before) / before:+.1f} %"
    print(f"{label:<46} {fmt(before):>10} {fmt(after):>10} {unit:<4} {text}".rstrip())


def print_design(result: dict) -> None:
    b, a = result["before"], result["after"]
    cases = ", ".join(c["name"] for c in result["cases"])
    print(f"clutch damper design, {cases}: {result['objective']}")
    for name, p in result["parameters"].items():
        d = p["display"]
        print(
            f"  {name}: {d['initial']:.1f} -> {d['value']:.1f} {d['unit']} "
            f"(bounds {d['bounds'][0]:.1f}-{d['bounds'][1]:.1f})"
            + (" at a bound" if p["at_bound"] else "")
        )
    print(f"{'':<46} {'before':>10} {'after':>10}")
    _row("clutch-mode frequency (modal)", b["modal_clutch_hz"], a["modal_clutch_hz"], "Hz")
    fb, fa = b["frequency_hz"], a["frequency_hz"]
    _row("3rd-order resonance at gearbox_input (run-up)", fb, fa, "Hz")
    _row("  peak amplitude", b["peak_rpm"], a["peak_rpm"], "rpm")
    rb, ra = b["clutch_relative_rms_rpm"], a["clutch_relative_rms_rpm"]
    _row("clutch relative speed RMS (run-up)", rb, ra, "rpm")
    _row("largest damper twist (run-up)", b["damper_twist_deg"], a["damper_twist_deg"], "deg")
    for name in result["constraints"]:
        mb, ma = b["margins"][name], a["margins"][name]
        _row(f"  margin {name} (<= 0 feasible)", mb, ma, "", 3, change=False)
    if b["fleet_peaks_rpm"]:
        for label, fn in (("mean", np.mean), ("p90", lambda x: np.percentile(x, 90))):
            _row(
                f"fleet peak, {label} of {len(b['fleet_peaks_rpm'])} trucks",
                float(fn(b["fleet_peaks_rpm"])),
                float(fn(a["fleet_peaks_rpm"])),
                "rpm",
            )
    v = result["verification"]
    print(
        f"verification: surrogate {v['surrogate_peak_rpm']:.2f} rpm (leave-one-out), "
        f"nonlinear {v['nonlinear_peak_rpm']:.2f} rpm: differ {100 * v['disagreement']:.1f} % "
        + ("(verified)" if v["verified"] else f"(> {100 * v['tolerance']:g} %: UNVERIFIED)")
    )
    if result["pareto"]:
        print("Pareto front (peak rpm / clutch RMS rpm / twist deg):")
        for p in result["pareto"]:
            shown = ", ".join(f"{x:.1f}" for x in p["display"])
            print(
                f"  [{shown}]: {p['peak_rpm']:.2f} / {p['clutch_relative_rms_rpm']:.2f} / "
                f"{p['damper_twist_deg']:.2f}"
            )
    print(f"{result['simulations']} nonlinear run-ups in {result['elapsed_s']:.0f} s")
    for w in result["warnings"]:
        print(f"warning: {w}")
