"""``torsion calibrate --posterior`` end to end on a synthetic campaign (modal fidelity: the
folder plumbing, the posterior files, the console lines and the corner plot)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import torsion.cli.main

from .conftest import write_campaign


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_posterior_from_a_campaign_folder(tmp_path, capsys):
    folder = write_campaign(
        tmp_path / "ingest", [("r1", 10, "full", 800.0), ("r2", 8, "empty", 940.0)]
    )
    out = tmp_path / "cal"
    args = ["calibrate", str(folder), "--out", str(out), "--free", "damper.main_stiffness"]
    args += ["--fidelity", "modal", "--executor", "serial", "--quiet", "--posterior"]
    args += ["--posterior-steps", "1500"]
    assert torsion.cli.main.main(args) == 0
    printed = capsys.readouterr().out
    assert "posterior (32 walkers x 1500 steps" in printed and "95 % credible" in printed
    result = json.loads((out / "calibration.json").read_text())
    post = json.loads((out / "posterior.json").read_text())
    assert result["posterior"]["walkers"] == post["walkers"] == 32
    p = result["parameters"]["damper.main_stiffness"]
    item = post["parameters"]["damper.main_stiffness"]
    # one parameter, nearly linear in the modal frequencies: the posterior is the fit's Gaussian
    assert item["mean"] == pytest.approx(p["value"], abs=0.3 * p["stderr"])
    assert item["sd"] == pytest.approx(p["stderr"], rel=0.25)
    lo, hi = item["interval_95"]
    assert lo < p["value"] < hi
    with np.load(out / "posterior_samples.npz") as data:
        assert list(data["names"]) == ["damper.main_stiffness"]
        assert data["samples"].shape[1] == 1
    from torsion.reports.posterior_plots import write_corner

    png = write_corner(out, tmp_path / "corner.png")
    assert png is not None and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the parameter table gives the measurement and model parts and the 95 % interval
    assert "95 % interval" in printed and "(meas." in printed
    assert "the after-fit values refer to:" in printed and "torsion modes --gear 10" in printed
    # the report shows the posterior (table and corner plot) and the identifiability table
    import shutil

    results = tmp_path / "results"
    shutil.copytree(out, results / "calibration")
    shutil.copytree(folder, results / "ingest")
    html = results / "report.html"
    assert torsion.cli.main.main(["report", str(results), "--html", str(html), "--quiet"]) == 0
    text = html.read_text()
    # the recording: the corner plot as an image, every sample of the free parameter
    import rerun.chunk as rc
    from torsion.reports.recording import record_calibration

    rrd = record_calibration(out, tmp_path / "cal.rrd")
    entities = {}
    for chunk in rc.RrdReader(rrd).stream():
        entities.setdefault(chunk.entity_path, []).append(chunk.to_record_batch().to_pydict())
    assert "/calibration/posterior/corner" in entities
    logged = [
        v[0]
        for batch in entities["/calibration/posterior/damper.main_stiffness"]
        for v in batch.get("Scalars:scalars", [])
        if v is not None
    ]
    with np.load(out / "posterior_samples.npz") as data:
        assert len(logged) == len(data["samples"])
        shown = result["parameters"]["damper.main_stiffness"]["display"]["value"] / p["value"]
        assert np.mean(logged) == pytest.approx(shown * data["samples"][:, 0].mean(), rel=1e-9)
    for anchor in (
        'id="calibration-posterior"',
        'id="calibration-identifiability"',
        'id="calibration-conditions"',
        "Corner plot of the posterior",
    ):
        assert anchor in text, anchor


def test_corner_plot_of_two_parameters(tmp_path):
    import matplotlib.image
    from torsion.reports.posterior_plots import corner_figure

    rng = np.random.default_rng(0)
    samples = rng.multivariate_normal([1.0, 2.0], [[1.0, 0.8], [0.8, 1.0]], size=4000)
    fig = corner_figure(samples, ["a", "b"], ["Nm", ""], [1.0, 2.0])
    path = tmp_path / "c.png"
    fig.savefig(path, dpi=50)
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 100 and image.shape[1] > 100
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 3  # two marginals and one joint
