"""``torsion optimize clutch``: the command of :mod:`torsion.calib.design` (parse, call down,
write and print the results)."""

from __future__ import annotations

import math
from pathlib import Path

from torsion.calib.design import DESIGN_METHODS, PLACE, DesignSettings, optimize_clutch
from torsion.calib.errors import CalibrationError


def optimize_clutch_command(args) -> int:
    from torsion.calib.campaign import Reporter
    from torsion.calib.executor import make_executor
    from torsion.calib.output import write_parameters, write_table
    from torsion.calib.targets import parse_throttle
    from torsion.fileio import write_json
    from torsion.model.params import load_parameters

    base = load_parameters(args.preset, args.params, args.overrides)
    try:
        gear = int(args.gear)
    except ValueError:
        raise CalibrationError(f"--gear {args.gear!r}: expected one gear number") from None
    throttle = parse_throttle(args.throttle, "--throttle")
    methods = DESIGN_METHODS if args.method == "all" else (args.method,)
    report = Reporter(args.quiet, prefix="optimize clutch")
    executor = make_executor(args.executor, args.workers)
    settings = DesignSettings(
        gear=gear,
        load=args.load,
        throttle=throttle,
        methods=tuple(methods),
        fidelity=args.fidelity,
        bounds=tuple(args.bounds),
        seed=args.seed,
        population=args.population,
        iterations=args.iterations or 20,
        check=not args.no_check,
    )
    try:
        result = optimize_clutch(base, settings, executor, report)
    finally:
        executor.close()
    calibrated = result.pop("calibrated")
    print_design(result)
    if args.out:
        out = Path(args.out)
        write_json(out / "optimization.json", result)
        rows = []
        for method, run in result["methods"].items():
            for h in run["history"]:
                rows.append(
                    {
                        "method": method,
                        "iteration": h["iteration"],
                        "evaluations": h["evaluations"],
                        "peak_rpm": h["peak_rpm"],
                        "main_stiffness [Nm/deg]": h["values"][0] * math.pi / 180.0,
                        "main_hysteresis [Nm]": h["values"][1],
                    }
                )
        write_table(
            out,
            "convergence",
            rows,
            [
                "method",
                "iteration",
                "evaluations",
                "peak_rpm",
                "main_stiffness [Nm/deg]",
                "main_hysteresis [Nm]",
            ],
            parquet=False,
        )
        write_parameters(
            out / "parameters.toml",
            calibrated,
            [f"Clutch damper optimised by torsion optimize clutch ({result['best_method']})."],
            base,
        )
        print(f"wrote {out / 'optimization.json'}, convergence.csv, parameters.toml")
    return 0


def _row(label, before, after, unit, digits=2):
    def fmt(v):
        return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"

    change = ""
    if before and after and math.isfinite(before) and math.isfinite(after) and before:
        change = f"{100.0 * (after - before) / before:+.1f} %"
    print(f"{label:<46} {fmt(before):>10} {fmt(after):>10} {unit:<4} {change}")


def print_design(result: dict) -> None:
    b, a = result["before"], result["after"]
    print(
        f"clutch damper optimisation, gear {result['case']['gear']}, {result['case']['load']}, "
        f"throttle {result['case']['throttle']:g}: best {result['best_method']}"
    )
    for name, p in result["parameters"].items():
        d = p["display"]
        print(
            f"  {name}: {d['initial']:.1f} -> {d['value']:.1f} {d['unit']} "
            f"(bounds {d['bounds'][0]:.1f}-{d['bounds'][1]:.1f})"
            + (" at a bound" if p["at_bound"] else "")
        )
    print(f"{'':<46} {'before':>10} {'after':>10}")
    _row("clutch-mode frequency (modal)", b["modal_clutch_hz"], a["modal_clutch_hz"], "Hz")
    rb, ra = b["response"][PLACE], a["response"][PLACE]
    _row(
        "3rd-order resonance at gearbox_input (response)",
        rb["frequency_hz"],
        ra["frequency_hz"],
        "Hz",
    )
    _row("  peak amplitude", rb["peak_amplitude_rpm"], ra["peak_amplitude_rpm"], "rpm")
    if "nonlinear" in b:
        nb, na = b["nonlinear"]["peaks"][PLACE], a["nonlinear"]["peaks"][PLACE]
        _row(
            "3rd-order resonance at gearbox_input (run-up)",
            nb["frequency_hz"],
            na["frequency_hz"],
            "Hz",
        )
        _row("  peak amplitude", nb["peak_amplitude_rpm"], na["peak_amplitude_rpm"], "rpm")
        _row(
            "clutch relative speed RMS (run-up)",
            b["nonlinear"]["clutch_relative_rms_rpm"],
            a["nonlinear"]["clutch_relative_rms_rpm"],
            "rpm",
        )
    print("convergence (best peak [rpm] by evaluations):")
    for method, run in result["methods"].items():
        marks = run["history"][:: max(1, len(run["history"]) // 6)] + run["history"][-1:]
        text = ", ".join(f"{h['evaluations']}: {h['peak_rpm']:.2f}" for h in marks)
        print(f"  {method}: {text}")
