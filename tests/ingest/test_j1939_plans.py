"""The workbench DBC's decoding plans shipped as JSON (``ingest/data/j1939_workbench.plans.json``):
the same plans as cantools reads from the DBC, the same decoded signals, and an ingest of MCAP
logs that never imports cantools (nor python-can through its ``tester``)."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
from torsion.ingest import j1939

PLAN_FIELDS = ("name", "spn", "unit", "start", "length", "little_endian", "signed", "scale")
ROOT = Path(__file__).resolve().parents[2]


def _flat(plans: tuple[dict, dict]) -> list:
    out = []
    for kind, groups in zip(("pgn", "standard"), plans, strict=True):
        for key, (message, signals) in sorted(groups.items()):
            shape = (message.name, message.frame_id, message.length, message.is_extended_frame)
            rows = [tuple(getattr(s, f) for f in (*PLAN_FIELDS, "offset")) for s in signals]
            out.append((kind, key, shape, rows))
    return out


def test_shipped_plans_are_cantools_plans():
    shipped = j1939._shipped_plans()
    assert shipped is not None, "the shipped plans do not match the DBC: write_workbench_plans()"
    from_cantools = j1939._message_plans(j1939.load_dbc(None))
    assert _flat(shipped) == _flat(from_cantools)
    assert len(shipped[0]) >= 6  # EEC1, EEC2, ETC2, CCVS1, CVW, ... all there


def test_shipped_file_is_up_to_date():
    path = j1939.workbench_dbc_path().with_name(j1939.WORKBENCH_PLANS)
    assert json.loads(path.read_text()) == json.loads(
        json.dumps(j1939.plans_record(path.parent / j1939.WORKBENCH_DBC))
    )


def test_same_signals_with_cantools_plans(monkeypatch):
    from torsion.ingest.testlog import read_testlog

    log = read_testlog(ROOT / "sample_data" / "logs" / "g10_full_pot.mcap")
    ours = j1939.decode(log.can_frames)
    monkeypatch.setattr(j1939, "_shipped_plans", lambda: None)
    theirs = j1939.decode(log.can_frames)
    assert len(ours) > 1000
    pd.testing.assert_frame_equal(ours, theirs)


def test_other_dbc_bytes_use_cantools(tmp_path, monkeypatch):
    """A DBC edited after the plans were written: the plans are refused, cantools reads it."""
    dbc = tmp_path / j1939.WORKBENCH_DBC
    dbc.write_text(j1939.workbench_dbc_path().read_text() + "\n")
    (tmp_path / j1939.WORKBENCH_PLANS).write_text(
        j1939.workbench_dbc_path().with_name(j1939.WORKBENCH_PLANS).read_text()
    )
    monkeypatch.setattr(j1939, "workbench_dbc_path", lambda: dbc)
    j1939._shipped_plans.cache_clear()
    try:
        assert j1939._shipped_plans() is None
        by_pgn, _ = j1939.decoding_plans(None)
        assert all(
            plan.cantools_signal is not None for _, plans in by_pgn.values() for plan in plans
        )
    finally:
        j1939._shipped_plans.cache_clear()


def test_mcap_ingest_imports_no_cantools(tmp_path):
    code = (
        "import sys\n"
        "from torsion.ingest.manifest import load_manifest\n"
        "from torsion.ingest.pipeline import ingest_batch\n"
        "m = load_manifest(sys.argv[1])\n"
        "m.files = [f for f in m.files if f.path.name == 'g10_full_pot.mcap']\n"
        "s = ingest_batch(m, sys.argv[2], progress=False)\n"
        "print(s['files'][0]['signal_rows'], sorted(k for k in ('cantools', 'can', 'asammdf', "
        "'scipy.ndimage') if k in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(ROOT / "sample_data" / "manifest.toml"), str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    )
    rows, loaded = done.stdout.strip().split(" ", 1)
    assert int(rows) > 1000
    assert loaded == "[]"
