"""``--orders`` of ``torsion calibrate`` and ``torsion run`` (issue 14: offer the orders where
they matter): targets from each order given, bad values and misplaced use as one-line errors."""

from __future__ import annotations

import json

import pytest

from torsion.cli.main import main

from .conftest import write_campaign


def test_calibrate_orders_gives_targets_of_each_order(tmp_path, capsys):
    folder = tmp_path / "ingest"
    write_campaign(folder, [("a", 10, "full", 900.0)], extra=(1.5, 1300.0))
    out = tmp_path / "cal"
    argv = ["calibrate", str(folder), "--orders", "1.5,3", "--fidelity", "modal"]
    rc = main([*argv, "--free", "damper.main_stiffness", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    data = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    orders = {
        (o["order"], o["quantity"])
        for o in data["cases"]
        if o["mode"] == "clutch" and o["quantity"] == "critical_speed"
    }
    assert orders == {(1.5, "critical_speed"), (3.0, "critical_speed")}


@pytest.mark.parametrize("bad", ["abc", "0", "3,-1"])
def test_calibrate_bad_orders_is_a_one_line_error(tmp_path, capsys, bad):
    folder = tmp_path / "ingest"
    write_campaign(folder, [("a", 10, "full", 900.0)])
    rc = main(["calibrate", str(folder), "--orders", bad, "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "orders" in err


def test_run_orders_without_a_calibration_table_says_so(tmp_path, capsys):
    manifest = tmp_path / "m.toml"
    manifest.write_text('[campaign]\nname = "x"\n\n[[files]]\npath = "none.mcap"\n', "utf-8")
    rc = main(["run", str(manifest), "--out", str(tmp_path / "o"), "--orders", "1.5"])
    err = capsys.readouterr().err
    assert rc == 2 and "[calibration]" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--free", "damper.main_stifness"], "did you mean damper.main_stiffness"),
        (
            ["--free", "damper.main_stiffness", "--bounds", "damper.main_stiffness=500:250 Nm/deg"],
            "need LO < HI, found 500 and 250 Nm/deg",
        ),
        (["--posterior-steps", "10"], "--posterior-steps 10"),
    ],
)
def test_option_typos_are_refused_before_the_campaign_is_read(tmp_path, capsys, extra, words):
    """The folder is not a campaign at all: the option's error comes first, so a typo costs no
    tracking."""
    from torsion.cli.main import main

    assert main(["calibrate", str(tmp_path), "--out", str(tmp_path / "cal"), *extra]) == 2
    err = capsys.readouterr().err
    assert words in err and "not a campaign folder" not in err


def test_the_cases_table_stays_aligned_and_a_ratio_has_no_unit(capsys):
    from torsion.cli.calibrate import _print_cases

    cases = [
        {
            "case": "g10_full_wot",
            "unit": "Hz",
            "target_hz": 42.1,
            "before_hz": 40.0,
            "after_hz": 42.0,
        },
        {
            "case": "g10_48400kg_throttle73pct_long_name",
            "unit": "1",
            "target_ratio": 0.12,
            "before_ratio": 0.1,
            "after_ratio": 0.119,
        },
    ]
    _print_cases(cases, lambda c: "clutch mode" if c["unit"] == "Hz" else "damping ratio")
    head, first, second = capsys.readouterr().out.splitlines()
    end = head.index("measured") + len("measured")  # the values right-aligned under it
    assert first.index("42.10") + 5 == second.index("0.12") + 4 == end
    assert first.endswith("  Hz") and second.endswith("0.12")  # no "1" for a ratio
