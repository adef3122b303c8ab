"""The figures the README quotes in its prose, from one generated file: ``docs/figures.json``.

    python tests/readme_figures.py                       # check the README against the file
    python tests/readme_figures.py --write --demo DIR [--junit FULL.xml --quick-junit QUICK.xml]
                                                         # write the file from a demo's results
                                                         # folder and two test runs' JUnit XML

A figure in the README's prose is marked where it stands, invisible on the rendered page:
``<!--fig:demo.tyre_relaxation_length-->0.4347 ± 0.0444 m<!--/fig-->``. The check
(``tests/test_readme_figures.py``) fails when a marked figure differs from the file's text for its
key, when a key is not in the file, or when a figure of the file is quoted nowhere; so one figure
cannot stand in two places with two values. ``--write`` computes every figure from the current
code's outputs (the demo's ``calibration.json``, the sample campaign's ``truth.toml``, the size of
the demo's folder, the test run's durations), formatted by :mod:`torsion.display`. The console
examples are checked by ``tests/readme_examples.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# the other documents whose figures are marked (checked as the README; a figure of the file
# must be quoted in one of them or in the README)
DOCUMENTS = (ROOT / "docs" / "design.md",)
FIGURES = ROOT / "docs" / "figures.json"
SPAN = re.compile(r"<!--fig:([\w.]+)-->(.*?)<!--/fig-->")


def spans(text: str) -> list[tuple[int, str, str]]:
    """(line number, key, quoted text) of every marked figure."""
    out = []
    for number, line in enumerate(text.split("\n"), start=1):
        out += [(number, m.group(1), m.group(2)) for m in SPAN.finditer(line)]
    return out


def quoted_elsewhere() -> set[str]:
    """The keys of the figures :data:`DOCUMENTS` quote."""
    return {key for doc in DOCUMENTS for _n, key, _s in spans(doc.read_text("utf-8"))}


def check_all(figures: dict) -> list[str]:
    """The README's and every other document's marked figures against ``figures``."""
    problems = check(README.read_text("utf-8"), figures, elsewhere=quoted_elsewhere())
    for doc in DOCUMENTS:
        problems += [
            p
            for p in check(doc.read_text("utf-8"), figures, f"docs/{doc.name}")
            if "quoted nowhere" not in p
        ]
    return problems


def check(
    text: str,
    figures: dict,
    name: str = "README.md",
    elsewhere: set[str] = frozenset(),
) -> list[str]:
    """What is wrong with the marked figures of ``text`` against ``figures`` (empty: nothing);
    ``elsewhere``: keys another document quotes (not missing from this one)."""
    problems = []
    quoted = set(elsewhere)
    for number, key, shown in spans(text):
        quoted.add(key)
        entry = figures.get(key)
        if entry is None:
            problems.append(f"{name} line {number}: figure {key!r} is not in {FIGURES.name}")
        elif shown != entry["text"]:
            problems.append(
                f"{name} line {number}: {key} is quoted as {shown!r}; {FIGURES.name} has "
                f"{entry['text']!r} ({entry['source']})"
            )
    for key in sorted(set(figures) - quoted):
        problems.append(f"{name}: figure {key!r} of {FIGURES.name} is quoted nowhere")
    return problems


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def demo_figures(demo: Path) -> dict:
    """The figures of a ``torsion demo`` results folder."""
    from torsion.model.params import load_parameters

    from torsion.display import number, with_sd

    calibration = json.loads((demo / "calibration" / "calibration.json").read_text("utf-8"))
    summary = json.loads((demo / "ingest" / "summary.json").read_text("utf-8"))
    truth = load_parameters(params_file=Path(summary["manifest"]).parent / "truth.toml")
    source = "torsion demo: calibration/calibration.json of its results folder"
    out = {}
    for key, short in (
        ("damper.main_stiffness", "damper_main_stiffness"),
        ("tyre.relaxation_length", "tyre_relaxation_length"),
    ):
        shown = calibration["parameters"][key]["display"]
        unit = shown["unit"]
        out[f"demo.{short}"] = {
            "text": with_sd(shown["value"], shown["stderr"], unit),
            "source": source,
        }
        scale = shown["value"] / calibration["parameters"][key]["value"]
        out[f"demo.{short}_truth"] = {
            "text": f"{truth.value(key) * scale:.4g} {unit}",  # a given value, as written
            "source": "sample_data/truth.toml",
        }
    size = _folder_bytes(demo)
    out["demo.results_size"] = {
        "text": f"{number(size / 1e6, 3)} MB",
        "source": "torsion demo: the size of its results folder",
    }
    return out


def design_figures(optimize_json: Path) -> dict:
    """The figures of ``python benchmarks/optimize.py``'s ``optimize.json`` (its runs: the
    defaults, the issue's wide bounds, the study's ranges, the fleet)."""
    from torsion.display import change, number

    runs = json.loads(optimize_json.read_text("utf-8"))
    source = "python benchmarks/optimize.py: optimize.json"
    out = {}

    def before_after(run: dict, key: str, unit: str) -> str:
        b, a = run["before"][key], run["after"][key]
        return f"{number(b)} → {number(a)} {unit} ({change(a, b)})"

    for name in ("default", "wide", "study", "fleet"):
        run = runs.get(name)
        if not run:
            continue
        design = ", ".join(
            f"{number(p['display']['value'])} {p['display']['unit']}"
            for p in run["parameters"].values()
        )
        out[f"design.{name}.design"] = {"text": design, "source": source}
        if name == "fleet":
            import numpy as np

            for stat, f in (("mean", np.mean), ("p90", lambda x: np.percentile(x, 90))):
                b = float(f(run["before"]["fleet_peaks_rpm"]))
                a = float(f(run["after"]["fleet_peaks_rpm"]))
                out[f"design.fleet.{stat}"] = {
                    "text": f"{number(b)} → {number(a)} rpm ({change(a, b)})",
                    "source": source,
                }
            continue
        out[f"design.{name}.peak"] = {
            "text": before_after(run, "peak_rpm", "rpm"),
            "source": source,
        }
        out[f"design.{name}.rms"] = {
            "text": before_after(run, "clutch_relative_rms_rpm", "rpm"),
            "source": source,
        }
    if "study" in runs:
        out["design.study.mode"] = {
            "text": before_after(runs["study"], "modal_clutch_hz", "Hz"),
            "source": source,
        }
    return out


def _wall_s(junit: Path) -> float:
    root = ET.parse(junit).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    return float(suite.get("time"))


def _slow_tests() -> set[str]:
    """The node ids (without parameters) of the tests marked slow (pytest's collection)."""
    argv = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "slow"]
    done = subprocess.run(
        [*argv, "-p", "no:cacheprovider"], capture_output=True, text=True, cwd=ROOT, check=False
    )
    return {line.split("[")[0] for line in done.stdout.splitlines() if "::" in line}


def tier_figures(full: Path, quick: Path) -> dict:
    """The test tiers' times: the wall time of one full run and of one quick-tier run
    (``--junitxml``), and the slow tier as its tests' own times in the full run."""
    root = ET.parse(full).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    slow_ids = _slow_tests()
    slow = 0.0
    for case in suite.iter("testcase"):
        node = case.get("classname", "").replace(".", "/") + ".py::" + case.get("name", "")
        if node.split("[")[0] in slow_ids:
            slow += float(case.get("time") or 0.0)
    source = f"{full.name}, {quick.name}: python -m pytest on 2 cores shared with other work"
    minutes = lambda s: f"{max(1, math.ceil(s / 60))} min"  # noqa: E731
    return {
        "tests.full": {"text": minutes(_wall_s(full)), "source": source},
        "tests.slow": {"text": minutes(slow), "source": source},
        "tests.quick": {"text": minutes(_wall_s(quick)), "source": source},
    }


def tier_walls(quick: Path, slow: Path) -> dict:
    """The test tiers' times as the README runs them: the wall time of the quick tier's run and
    of the slow tier's (``--junitxml`` of each; on two processes the slow tests' own times add
    up to about twice the wall), the full run their sum."""
    quick_s, slow_s = _wall_s(quick), _wall_s(slow)
    source = f"{quick.name}, {slow.name}: the README's two pytest runs (-n 2) on 2 cores"
    minutes = lambda s: f"{max(1, math.ceil(s / 60))} min"  # noqa: E731
    return {
        "tests.full": {"text": minutes(quick_s + slow_s), "source": source},
        "tests.slow": {"text": minutes(slow_s), "source": source},
        "tests.quick": {"text": minutes(quick_s), "source": source},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help="write docs/figures.json")
    parser.add_argument("--demo", type=Path, help="a torsion demo results folder (--write)")
    parser.add_argument("--junit", type=Path, help="a full test run's JUnit XML (--write)")
    parser.add_argument("--quick-junit", type=Path, help="a quick-tier run's JUnit XML (--write)")
    parser.add_argument("--slow-junit", type=Path, help="a slow-tier run's JUnit XML (--write)")
    parser.add_argument(
        "--design", type=Path, help="benchmarks/optimize.py's optimize.json (--write)"
    )
    args = parser.parse_args(argv)
    figures = json.loads(FIGURES.read_text("utf-8")) if FIGURES.is_file() else {}
    if args.write:
        if args.demo:
            figures.update(demo_figures(args.demo))
        if args.design:
            figures.update(design_figures(args.design))
        if args.junit and args.quick_junit:
            figures.update(tier_figures(args.junit, args.quick_junit))
        elif args.slow_junit and args.quick_junit:
            figures.update(tier_walls(args.quick_junit, args.slow_junit))
        FIGURES.write_text(json.dumps(figures, indent=1, ensure_ascii=False) + "\n", "utf-8")
        print(f"wrote {FIGURES} ({len(figures)} figures)")
        return 0
    problems = check_all(figures)
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
