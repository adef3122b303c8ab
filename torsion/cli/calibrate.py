"""Commands of the calibration package: ``calibrate`` and ``optimize clutch``.

Only argparse is imported at module level; numpy, scipy and the model are imported by the
command functions, so ``torsion --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
import sys

from torsion.display import number


def _add_run_options(p: argparse.ArgumentParser, population_default: int = 30) -> None:
    group = p.add_argument_group("optimiser and executor")
    group.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    group.add_argument(
        "--population",
        type=int,
        default=population_default,
        help=f"swarm / population size (pso, ga, de; default {population_default})",
    )
    group.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="iterations (pso, ga, de: generations, default 20; lsq: residual evaluations, "
        "default 50; anneal/sa: budget = population x (iterations + 1) evaluations)",
    )
    group.add_argument(
        "--executor",
        default="local",
        metavar="local|serial|dask://HOST:PORT",
        help="where evaluations run: a local process pool (default), this process, or a "
        "dask.distributed scheduler",
    )
    group.add_argument(
        "--workers", type=int, default=None, help="local pool size (default: all cores)"
    )
    group.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def register(subparsers) -> None:
    from torsion.cli.model import add_model_options

    p = subparsers.add_parser(
        "calibrate",
        help="fit the model to measured resonances, per case and jointly",
        description=(
            "Fit free parameters of the model to targets from tracked runs (CAMPAIGN_DIR, as "
            "written by 'torsion ingest --out DIR') or a targets TOML, per gear/load/throttle "
            "case and jointly. Writes parameters.toml, calibration.json, cases.csv/.parquet and "
            "convergence.csv to --out."
        ),
    )
    p.add_argument(
        "campaign", nargs="?", metavar="CAMPAIGN_DIR", help="ingested runs (runs.csv, runs/)"
    )
    p.add_argument("--targets", metavar="FILE.toml", help="targets typed in a TOML ([[target]])")
    add_model_options(p, gear=False)
    group = p.add_argument_group("calibration")
    _add_parameter_options(group)
    _add_method_options(group)
    _add_posterior_options(group)
    group.add_argument("--resume", action="store_true", help="skip cases finished in --out")
    group.add_argument("--out", required=True, metavar="DIR", help="results folder (created)")
    group.add_argument("--rrd", metavar="FILE", help="also write a rerun recording of the fit")
    _add_run_options(p)
    p.set_defaults(func=cmd_calibrate)

    _register_optimize(subparsers)


def _add_parameter_options(group) -> None:
    """What is fitted: the free parameters, their bounds and priors."""
    group.add_argument(
        "--free",
        action="append",
        default=[],
        metavar="KEY[,KEY…]",
        help="free parameters: keys, KEY[GEAR], KEY+KEY (a common factor) or halfshafts "
        "(default: from the targets' modes: damper.main_stiffness; halfshafts, "
        "tyre.relaxation_length; damper.viscous_damping)",
    )
    group.add_argument(
        "--bounds",
        action="append",
        default=[],
        metavar="KEY=LO:HI [UNIT]",
        help="bounds, e.g. 'damper.main_stiffness=250:450 Nm/deg', 'halfshafts=0.7:1.4', "
        "'tyre.relaxation_length=-30%%:+30%%' (default: half to twice the initial value)",
    )
    group.add_argument(
        "--prior",
        action="append",
        default=[],
        metavar="KEY=MEAN±SD [UNIT]",
        help="Gaussian prior, e.g. 'damper.main_stiffness=379±20 Nm/deg' or '…=379+-5%%'",
    )


def _add_method_options(group) -> None:
    """How it is fitted: the optimisers, the fidelity, the fits, the tracking and orders."""
    group.add_argument(
        "--method",
        default="lsq",
        choices=("lsq", "de", "anneal", "pso"),
        help="optimiser: least squares, differential evolution, annealing, particle swarm "
        "(default lsq)",
    )
    group.add_argument(
        "--case-method",
        default=None,
        choices=("lsq", "de", "anneal", "pso"),
        help="optimiser of the per-case fits (default: --method)",
    )
    group.add_argument(
        "--fidelity",
        default=None,
        choices=("corrected", "modal", "response", "nonlinear"),
        help="corrected (default for CAMPAIGN_DIR): the linear model plus a per-target "
        "correction from nonlinear runs simulated and tracked like the measurements, "
        "iterated until the parameters stop moving; modal: linear-model frequencies only; "
        "response: steady-state "
        "order response; nonlinear: nonlinear runs in every evaluation (slow). Default for "
        "--targets (no measured run to simulate like for like): modal",
    )
    group.add_argument(
        "--fits",
        default="both",
        choices=("both", "joint", "cases"),
        help="per-case fits, the joint fit, or both (default)",
    )
    group.add_argument(
        "--tracking",
        default="map",
        choices=("map", "vkf"),
        help="tracking method for campaign runs and simulated run-ups (default map)",
    )
    group.add_argument(
        "--orders",
        default="3",
        metavar="ORDER[,ORDER…]",
        help="engine orders whose resonances in CAMPAIGN_DIR's runs are the targets (default 3, "
        "the firing order of a six-cylinder four-stroke engine), e.g. '1.5,3'. An order o "
        "needs speeds sampled above about 2.2 o n/60 Hz at engine speed n: a CAN engine speed "
        "at 100 Hz carries order 3 up to ~900 rpm only, pickup or encoder channels carry all",
    )


def _add_posterior_options(group) -> None:
    """The posterior sample and the unfreed parameters' propagation."""
    group.add_argument(
        "--posterior",
        action="store_true",
        help="also sample the free parameters' posterior (emcee over an emulator of the "
        "corrected surrogate, the unfreed parameters marginalised): posterior.json, "
        "posterior_samples.npz, a corner plot in the report and the recording",
    )
    group.add_argument(
        "--posterior-steps",
        type=int,
        default=5000,
        metavar="N",
        help="steps of every walker (default 5000; the first 30 %% are discarded)",
    )
    group.add_argument(
        "--no-nuisance",
        action="store_true",
        help="do not propagate the unfreed parameters' priors (the uncertainties then leave "
        "out everything not freed: for comparison only)",
    )


def _register_optimize(subparsers) -> None:
    from torsion.cli.model import add_model_options

    p = subparsers.add_parser(
        "optimize",
        help="design optimisation (clutch damper)",
        description="Design optimisation of the powertrain; see 'torsion optimize clutch -h'.",
    )
    designs = p.add_subparsers(dest="design", metavar="DESIGN")
    from torsion.cli.design import add_clutch_parser

    c = add_clutch_parser(designs, add_model_options)
    _add_run_options(c)
    c.set_defaults(func=cmd_optimize_clutch)
    p.set_defaults(func=lambda args: _help(p))


def _help(parser) -> int:
    parser.print_help()
    return 2


def cmd_calibrate(args) -> int:
    """The calibration folder is a unit of work (torsion.fileio.results_stage)."""
    from torsion.fileio import results_stage

    with results_stage(args.out, "calibrate", keep_stale=args.resume):
        return _cmd_calibrate(args)


def _cmd_calibrate(args) -> int:
    from torsion.calib.campaign import Reporter, Settings, calibrate
    from torsion.calib.errors import CalibrationError
    from torsion.calib.targets import (
        as_orders,
        campaign_tracking,
        read_targets_toml,
        targets_from_campaign,
    )
    from torsion.cli.notices import notices_of
    from torsion.model.params import load_parameters

    if (args.campaign is None) == (args.targets is None):
        raise CalibrationError("give either CAMPAIGN_DIR or --targets FILE.toml (one of them)")
    for name in ("population", "iterations", "workers"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise CalibrationError(f"--{name} {value}: expected a positive number")
    if args.posterior_steps < 100:
        raise CalibrationError(f"--posterior-steps {args.posterior_steps}: expected >= 100")
    base = load_parameters(args.preset, args.params, args.overrides)
    notices_of(args).extend(base.implausible())
    if args.free:  # a typo in --free, --bounds or --prior refused before any tracking
        from torsion.calib.free import apply_bounds, apply_priors, parse_free

        free = parse_free(args.free, base)
        apply_priors(apply_bounds(free, args.bounds), args.prior)
    report = Reporter(args.quiet)
    orders = as_orders(args.orders)
    if args.targets:
        if orders != (3.0,):
            raise CalibrationError(
                f"--orders {args.orders}: only for CAMPAIGN_DIR (typed targets give each "
                "target's order in the TOML: order = ...)"
            )
        targets = read_targets_toml(args.targets, base)
    else:
        from torsion.calib.executor import make_executor

        executor = make_executor(args.executor, args.workers)
        try:
            targets = targets_from_campaign(
                args.campaign,
                base,
                campaign_tracking(orders, args.tracking),
                mapper=executor.map,
                progress=report,
            )
        finally:
            executor.close()
    settings = Settings(
        method=args.method,
        fidelity=args.fidelity or ("modal" if args.targets else "corrected"),
        seed=args.seed,
        population=args.population,
        iterations=args.iterations,
        tracking=args.tracking,
        fits=args.fits,
        case_method=args.case_method,
        executor=args.executor,
        workers=args.workers,
        resume=args.resume,
        quiet=args.quiet,
        nuisance=not args.no_nuisance,
        posterior=args.posterior,
        posterior_steps=args.posterior_steps,
    )
    result = calibrate(
        base, targets, args.out, args.free, args.bounds, args.prior, settings, report
    )
    print_summary(result)
    from pathlib import Path

    from torsion.cli.notices import notices_of

    notices_of(args).extend(result.warnings, where=Path(args.out) / "calibration.json")
    if args.rrd:
        from torsion.reports.recording import record_calibration

        record_calibration(args.out, args.rrd)
        print(f"wrote {args.rrd}")
    return 0


def print_summary(result) -> None:
    """The console summary of a :class:`~torsion.calib.result.CalibrationResult`."""
    from torsion.calib.writing import target_label

    chi2 = result.chi2_per_dof
    measured = result.get("chi2_per_dof_measurement")
    print(
        f"calibration ({result.method}, {result.fidelity}): cost "
        f"{result.cost_before:.4g} -> {result.cost:.4g}"
        + (f", chi2/dof {chi2:.3g}" if math.isfinite(chi2) else "")
        + (
            f" (with the unfreed parameters' spread; {measured:.3g} with the targets' sigmas alone)"
            if measured is not None and result.get("nuisance")
            else ""
        )
    )
    print_parameters(result)
    _print_identifiability(result)
    _print_cases(result.cases, target_label)
    posterior = result.get("posterior")
    if posterior:
        print(
            f"posterior ({posterior['walkers']} walkers x {posterior['steps']} steps, "
            f"{posterior['effective_samples']:.0f} effective samples):"
        )
        for name, item in posterior["parameters"].items():
            p = result.parameters.get(name)
            scale = p.display_value / p.value if p is not None and p.value else 1.0
            lo, hi = (v * scale for v in item["interval_95"])
            print(
                f"  {name}: mean {item['mean'] * scale:.5g}, sd {item['sd'] * scale:.3g}, "
                f"95 % credible {lo:.5g} - {hi:.5g} {p.display_unit if p else ''}".rstrip()
                + f" (autocorrelation {item['autocorrelation_steps']:.0f} steps)"
            )
    conditions = result.get("conditions") or {}
    if conditions:
        print("the after-fit values refer to:")
        for name, c in conditions.items():
            print(f"  {name}: {c['text']}; repeat: {c['repeat']} --params PARAMETERS.toml")
    misfit = result.get("misfit") or []
    for text in misfit:
        print(f"MISFIT: {text}")
    print_quality(result)


def _print_cases(cases, target_label) -> None:
    """The targets before and after, one a line, the columns as wide as their longest entry
    (a case named after a long log stays aligned); a ratio (damping) has no unit."""
    rows = []
    for c in cases:
        key = {"Hz": "hz", "1": "ratio"}.get(c["unit"], "rpm")
        unit = "" if c["unit"] == "1" else c["unit"]
        values = (c[f"target_{key}"], c[f"before_{key}"], c[f"after_{key}"])
        rows.append((c["case"], target_label(c), *(f"{v:.2f}" for v in values), unit))
    wide_case = max([4, *(len(r[0]) for r in rows)])
    wide_label = max([6, *(len(r[1]) for r in rows)])
    print(
        f"{'case':<{wide_case}} {'target':<{wide_label}} {'measured':>10} {'before':>10} "
        f"{'after':>10}  unit"
    )
    for case, label, target, before, after, unit in rows:
        print(
            f"{case:<{wide_case}} {label:<{wide_label}} {target:>10} {before:>10} {after:>10}"
            f"  {unit}".rstrip()
        )


def print_parameters(result) -> None:
    """The calibrated parameters, one a line: start, calibrated, standard error (its
    measurement and model parts), the 95 % interval, the change from the start and the unit,
    every number by :mod:`torsion.display` (``torsion calibrate`` and ``torsion run``)."""
    print(
        f"{'parameter':<32} {'initial':>10} {'calibrated':>11} {'stderr':>9} "
        f"{'(meas.':>8} {'model)':>8} {'95 % interval':>21} {'change':>9}  unit"
    )
    for name, p in result.fitted.items():
        print(_parameter_line(name, p))


def print_quality(result) -> None:
    """The fit quality line: χ²/dof against its limit, and the worst targets."""
    quality = result.quality
    if math.isfinite(quality.chi2_per_dof):
        print(
            f"fit quality: chi2/dof {number(quality.chi2_per_dof, 3)} (limit {quality.limit:g}"
            + ("" if quality.acceptable else "; NOT acceptable")
            + "); worst: "
            + "; ".join(
                f"{w['case']} {w['target']} {w['residual_sigma']:+.1f} sigma" for w in quality.worst
            )
        )


def _parameter_line(name, p) -> str:
    from torsion.display import change

    def num(v, width, digits=4):
        return f"{number(v, digits):>{width}}"

    sd = p.display_stderr
    interval = (
        f"{number(p.display_value - 1.96 * sd)} - {number(p.display_value + 1.96 * sd)}"
        if math.isfinite(sd)
        else "undetermined"
    )
    line = (
        f"{name:<32} {num(p.display_initial, 10)} {num(p.display_value, 11)} "
        f"{num(sd, 9, 3)} {num(p.display_stderr_measurement, 8, 3)} "
        f"{num(p.display_stderr_model, 8, 3)} {interval:>21} "
        f"{change(p.display_value, p.display_initial):>9}  {p.display_unit}"
        + ("  (at a bound)" if p.at_bound else "")
    )
    if p.model_sources and math.isfinite(p.display_stderr_model):
        scale = p.display_value / p.value if p.value else 1.0
        parts = ", ".join(
            f"{s['parameter']} {number(abs(s['shift']) * scale, 3)}" for s in p.model_sources[:3]
        )
        line += f"\n{'':<32}   model part mostly from (one sd each): {parts}"
    return line


def _print_identifiability(result) -> None:
    """Per free parameter: which cases pin it, its correlations, whether it is determined."""
    ident = result.get("identifiability") or {}
    if not ident:
        return
    print("identifiability (share of each parameter's information; correlations):")
    for name, item in ident.items():
        cases = ", ".join(f"{c} {100 * v:.0f} %" for c, v in item["cases"].items() if v >= 0.05)
        corr = ", ".join(
            f"{other} {c:+.2f}" for other, c in item["correlations"].items() if abs(c) >= 0.3
        )
        rel = item.get("relative_stderr")
        state = (
            f"determined to {100 * rel:.2g} %"
            if item["determined"] and rel is not None
            else "NOT determined by these targets"
        )
        print(
            f"  {name}: {state}; pinned by {cases or 'no case'}"
            + (f"; correlated with {corr}" if corr else "")
        )


def cmd_optimize_clutch(args) -> int:
    from torsion.cli.design import optimize_clutch_command

    return optimize_clutch_command(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use the torsion command")
