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
