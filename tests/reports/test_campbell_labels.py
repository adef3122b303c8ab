"""Campbell diagram labels: no two label boxes (nor a label and the title) intersect.

The truth is geometric: matplotlib's own text extents in display pixels after the figure is
drawn (the same renderer that writes the PNG). The preset truck's four wheel modes end within
1 Hz of one another at 2200 rpm and its two mesh orders leave the diagram 2 rpm apart, so the
labels as first placed do overlap (checked below, so the test can fail).
"""

from __future__ import annotations

import itertools

import matplotlib.pyplot as plt
import pytest
from torsion.model.campbell import campbell
from torsion.model.params import load_parameters
from torsion.model.powertrain import Powertrain
from torsion.reports.modal_plots import campbell_figure, text_box


def _boxes(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    texts = [t for t in ax.texts if t.get_visible() and t.get_text()]
    labels = [(t.get_text(), text_box(t, renderer)) for t in texts]
    labels.append(("title", text_box(ax.title, renderer)))
    return texts, labels


@pytest.mark.parametrize(("gear", "load"), [(10, "full"), (1, "empty"), (16, "full"), (6, "empty")])
def test_campbell_labels_do_not_overlap(gear, load):
    result = campbell(Powertrain(load_parameters().with_load(load)), gear)
    fig = campbell_figure(result)
    try:
        texts, labels = _boxes(fig)
        overlapping = [
            (a, b)
            for (a, box_a), (b, box_b) in itertools.combinations(labels, 2)
            if box_a.overlaps(box_b)
        ]
        assert not overlapping
        # nothing silently lost: every mode and order label is drawn or named in the note
        shown = " ".join(t.get_text() for t in texts)
        for line in result.orders:
            if line.order * result.rpm[0] / 60.0 < fig.axes[0].get_ylim()[1]:
                assert line.label in shown
        assert f"{result.kinds[len(result.rpm) // 2].index('clutch') + 1} clutch" in shown
    finally:
        plt.close(fig)


def test_first_placement_overlaps_so_the_check_can_fail(monkeypatch):
    """Without the separation the preset truck's labels do collide (the defect of issue 14)."""
    import torsion.reports.modal_plots as modal_plots

    monkeypatch.setattr(modal_plots, "separate_labels", lambda *a, **k: None)
    result = campbell(Powertrain(load_parameters().with_load("full")), 10)
    fig = modal_plots.campbell_figure(result)
    try:
        _, labels = _boxes(fig)
        assert any(a.overlaps(b) for (_, a), (_, b) in itertools.combinations(labels, 2))
    finally:
        plt.close(fig)
