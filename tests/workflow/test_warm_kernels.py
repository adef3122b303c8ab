"""The kernel warm-ups (torsion.workflow.warm) over the shared numba cache (torsion.deploy)."""

from __future__ import annotations

import pytest


def test_warm_kernels(monkeypatch):
    from torsion import deploy
    from torsion.workflow import warm

    with pytest.raises(ValueError, match="unknown kernel"):
        warm.warm_kernels(("simulation",))
    seconds = warm.warm_kernels(("edges",))
    assert set(seconds) == {"edges"} and seconds["edges"] >= 0.0
    # no cache: a warm-up would serve no other process, nothing is compiled or started
    monkeypatch.setattr(deploy, "_CACHE_DISABLED", True)
    assert warm.warm_kernels() == {}
    assert warm.start_warm_kernels() is None


def test_importing_torsion_loads_no_layer():
    # the shared bottom layer (torsion/__init__, torsion.deploy) imports nothing above it: a
    # fresh `import torsion` loads no ingest, model or workflow module
    import subprocess
    import sys

    code = (
        "import sys, torsion\nprint(sorted(m for m in sys.modules if m.startswith('torsion.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = eval(out.stdout)
    assert not [m for m in loaded if m.split(".")[1] in ("ingest", "model", "calib", "workflow")]
    assert "torsion.deploy" in loaded


def test_a_campaign_manifest_problem_names_the_file(tmp_path):
    # the one TOML reader with errors (torsion.fileio.read_toml), as the campaign chain reads
    from torsion.workflow.campaign import CampaignError, load_plan

    with pytest.raises(CampaignError, match=r"manifest .*nope\.toml does not exist"):
        load_plan(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('[campaign]\nname = "x"\n[tracking\n', encoding="utf-8")
    with pytest.raises(CampaignError, match=r"bad\.toml: malformed TOML: .*line 3"):
        load_plan(bad)
    bad.write_text('[campaign]\nname = "x"\n[tracking]\noders = [3]\n', encoding="utf-8")
    with pytest.raises(CampaignError, match=r"bad\.toml: \[tracking\]: unknown tracking setting"):
        load_plan(bad)
    bad.write_bytes(b'[campaign]\nname = "\xff"\n')
    with pytest.raises(CampaignError, match=r"bad\.toml: not UTF-8 text"):
        load_plan(bad)


@pytest.mark.parametrize(
    ("tables", "words"),
    [
        ('[tracking]\nmethod = "vfk"\n', r"\[tracking\]: unknown tracking method 'vfk'"),
        (
            '[calibration]\nfree = ["damper.main_stifness"]\n',
            r"\[calibration\] free: damper\.main_stifness: .*did you mean damper\.main_stiffness",
        ),
        (
            '[calibration]\nfree = ["damper.main_stiffness"]\n'
            'bounds = ["damper.main_stiffness=500:250 Nm/deg"]\n',
            r"\[calibration\] bounds: .*need LO < HI, found 500 and 250 Nm/deg",
        ),
        ('[calibration]\ntracking = "fft"\n', r"\[calibration\] tracking: unknown tracking method"),
    ],
)
def test_a_campaign_plan_is_checked_before_any_work(tmp_path, tables, words):
    """A typo in [tracking] or [calibration] is found when the manifest is read, naming the
    manifest and the table, not after ingest and tracking (torsion run)."""
    from torsion.workflow.campaign import CampaignError, load_plan

    manifest = tmp_path / "campaign.toml"
    manifest.write_text('[campaign]\nname = "x"\n' + tables, encoding="utf-8")
    with pytest.raises(CampaignError, match=r"campaign\.toml: " + words):
        load_plan(manifest)


def test_the_order_hint_follows_the_orders():
    from torsion.workflow.campaign import _order_hint

    assert "3rd order" in _order_hint((3.0,)) and "torsion run --orders" in _order_hint((3.0,))
    low = _order_hint((0.5,))
    assert "Order 0.5" in low and "3rd" not in low and "lower orders" not in low
