"""Figures of the linear model: Campbell diagram, order responses, modal energy, mode shapes.

Plots live here, never in the core (house style); every function writes a PNG and returns its
path. matplotlib runs headless (Agg).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from torsion.fileio import write_atomic
from torsion.vocabulary import PLACES

_KIND_COLOURS = {"shuffle": "tab:green", "clutch": "tab:red"}


def _save(fig, path: str | Path) -> Path:
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, buffer.getvalue())


def plot_campbell(result, path, max_frequency_hz: float | None = None) -> Path:
    """Natural frequencies and order lines against engine speed, with the crossings marked."""
    return _save(campbell_figure(result, max_frequency_hz), path)


def campbell_figure(result, max_frequency_hz: float | None = None):
    """The Campbell diagram as a matplotlib figure, its labels placed so that none overlaps
    another or the title (:func:`separate_labels`)."""
    fig, ax = plt.subplots(figsize=(9, 6))
    rpm = result.rpm
    top = max_frequency_hz or max(300.0, 1.2 * 9 * rpm[-1] / 60.0 / 3)
    mid = len(rpm) // 2
    mode_labels, order_labels = [], []
    for m in range(result.frequencies_hz.shape[1]):
        kind = result.kinds[mid][m]
        if kind == "rigid" or result.frequencies_hz[:, m].min() > top:
            continue
        colour = _KIND_COLOURS.get(kind, "0.45")
        ax.plot(
            rpm, result.frequencies_hz[:, m], color=colour, lw=1.6 if kind in _KIND_COLOURS else 1.0
        )
        if result.frequencies_hz[-1, m] <= top:
            mode_labels.append(
                ax.annotate(
                    f"{m + 1} {kind}",
                    (rpm[-1], result.frequencies_hz[-1, m]),
                    fontsize=7,
                    color=colour,
                    xytext=(3, 0),
                    textcoords="offset points",
                    va="center",
                )
            )
    styles = {"engine": "-", "cardan": ":", "mesh": "--"}
    for line in result.orders:
        ax.plot(
            rpm,
            line.order * rpm / 60.0,
            styles.get(line.kind, "-"),
            color="tab:blue",
            lw=0.9,
            alpha=0.8,
        )
        x = rpm[-1] if line.order * rpm[-1] / 60 < top else 60 * top / line.order
        if x < rpm[0]:
            continue  # the order line is above the diagram over the whole speed range
        order_labels.append(
            ax.annotate(
                line.label,
                (x, min(line.order * x / 60, top)),
                fontsize=7,
                color="tab:blue",
                xytext=(-4, 4),
                textcoords="offset points",
                ha="right",
            )
        )
    for c in result.crossings:
        if c["frequency_hz"] <= top:
            ax.plot(
                c["rpm"],
                c["frequency_hz"],
                "o",
                ms=4,
                mfc="none",
                color=_KIND_COLOURS.get(c["kind"], "k"),
            )
    ax.set_xlim(rpm[0], rpm[-1])
    ax.set_ylim(0, top)
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title(f"Campbell diagram, gear {result.gear}, {result.load_kg / 1000:.1f} t")
    ax.grid(alpha=0.3)
    separate_labels(fig, ax, mode_labels, order_labels)
    return fig


def _points_per_pixel(fig) -> float:
    return 72.0 / fig.dpi


def text_box(text, renderer):
    """The display-pixel box of a label's text alone (an annotation's own extent would include
    its leader line)."""
    from matplotlib.text import Text

    return Text.get_window_extent(text, renderer)


def separate_labels(fig, ax, margin_labels, inner_labels, gap_px: float = 1.0) -> None:
    """Move labels so that no two text boxes intersect (nor the title).

    ``margin_labels`` (the modes' names beside the right axis, one per line end) are stacked in
    one column: sorted by their line's height, each is pushed up just far enough to clear the one
    below, then the column is pushed down from the top when it overflows; a moved label gets a
    thin leader line to its line's end. ``inner_labels`` (the order lines' names) are placed
    greedily in their order: each takes the first offset of a fixed candidate list (its own place,
    then steps down/up along the line end and to the left) whose box clears every box placed
    before; one that finds none is dropped and its name goes into the legend line below the axes.
    """
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    scale = _points_per_pixel(fig)
    _stack_margin_labels(ax, margin_labels, renderer, scale, gap_px)
    fig.canvas.draw()
    taken = [text_box(t, renderer) for t in margin_labels]
    title = ax.title
    if title.get_text():
        taken.append(text_box(title, renderer))
    dropped = _place_inner_labels(inner_labels, taken, renderer, scale, gap_px)
    if dropped:
        ax.text(
            0.0,
            -0.12,
            "not labelled for want of room: " + "; ".join(dropped),
            transform=ax.transAxes,
            fontsize=7,
            color="tab:blue",
            va="top",
        )


def _stack_margin_labels(ax, margin_labels, renderer, scale: float, gap_px: float) -> None:
    """The margin column of :func:`separate_labels`: a 1-D stacking in display pixels (the moved
    labels replace theirs in ``margin_labels``, with a leader line)."""
    boxes = {id(t): text_box(t, renderer) for t in margin_labels}
    column = sorted(margin_labels, key=lambda t: boxes[id(t)].y0)
    axes_box = ax.get_window_extent(renderer)
    wanted = [boxes[id(t)].y0 for t in column]
    heights = [boxes[id(t)].height + gap_px for t in column]
    placed_y = []
    for i, y in enumerate(wanted):
        placed_y.append(max(y, placed_y[-1] + heights[i - 1]) if i else y)
    limit = axes_box.y1 + 0.5 * (heights[-1] if heights else 0.0)
    for i in range(len(placed_y) - 1, -1, -1):
        ceiling = limit - heights[i] if i == len(placed_y) - 1 else placed_y[i + 1] - heights[i]
        placed_y[i] = min(placed_y[i], ceiling)
    for text, y, y_wanted in zip(column, placed_y, wanted, strict=True):
        shift_px = y - y_wanted
        if abs(shift_px) <= 0.5:
            continue
        dx, dy = text.xyann
        colour = text.get_color()
        moved = ax.annotate(
            text.get_text(),
            text.xy,
            xytext=(dx + 8.0, dy + shift_px * scale),
            textcoords="offset points",
            fontsize=text.get_fontsize(),
            color=colour,
            va="center",
            arrowprops={
                "arrowstyle": "-",
                "lw": 0.5,
                "color": colour,
                "shrinkA": 0,
                "shrinkB": 0,
                "relpos": (0.0, 0.5),
            },
        )
        text.remove()
        margin_labels[margin_labels.index(text)] = moved


def _place_inner_labels(inner_labels, taken, renderer, scale: float, gap_px: float) -> list[str]:
    """The order labels of :func:`separate_labels`, greedily; returns the names dropped."""
    dropped = []
    for text in inner_labels:
        h_pt = text_box(text, renderer).height * scale + gap_px * scale
        w_pt = text_box(text, renderer).width * scale
        base = text.xyann
        candidates = [(0.0, 0.0)]
        for k in range(1, 9):
            candidates += [(0.0, -k * h_pt), (0.0, k * h_pt)]
        for k in range(1, 5):
            candidates += [(-k * 0.5 * w_pt, 0.0), (-k * 0.5 * w_pt, -h_pt)]
        for dx, dy in candidates:
            text.xyann = (base[0] + dx, base[1] + dy)
            box = text_box(text, renderer)
            if not any(box.overlaps(other) for other in taken):
                taken.append(box)
                break
        else:
            text.xyann = base
            text.set_visible(False)
            dropped.append(text.get_text())
    return dropped


def plot_order_response(result, path, places=None) -> Path:
    """Peak speed fluctuation per order against engine speed, one panel per order."""
    places = places or [p for p in PLACES if p in result.places]
    fig, axes = plt.subplots(
        len(result.orders), 1, figsize=(9, 2.8 * len(result.orders)), sharex=True, squeeze=False
    )
    for ax, order in zip(axes[:, 0], result.orders, strict=True):
        for place in places:
            ax.plot(result.rpm, result.amplitude(order, place), label=place)
        ax.set_ylabel(f"order {order:g}\nspeed fluct. [rpm, peak]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=3)
    axes[-1, 0].set_xlabel("engine speed [rpm]")
    axes[0, 0].set_title(
        f"Forced response, gear {result.gear}, {result.load_kg / 1000:.1f} t, "
        f"throttle {result.throttle:.0%}"
    )
    return _save(fig, path)


def plot_modal_energy(modal, path) -> Path:
    """Strain-energy fraction of every spring in every vibrational mode (the study's Figure 17)."""
    flexible = [r for r in range(len(modal.frequencies_hz)) if not modal.rigid[r]]
    data = modal.energy[:, flexible] * 100.0
    fig, ax = plt.subplots(
        figsize=(1.0 + 0.6 * len(flexible), 0.8 + 0.35 * len(modal.spring_names))
    )
    image = ax.imshow(data, aspect="auto", cmap="magma_r", vmin=0, vmax=100)
    ax.set_xticks(
        range(len(flexible)),
        [f"{r + 1}\n{modal.frequencies_hz[r]:.1f} Hz" for r in flexible],
        fontsize=7,
    )
    ax.set_yticks(range(len(modal.spring_names)), modal.spring_names, fontsize=8)
    for j in range(data.shape[0]):
        for i in range(data.shape[1]):
            if data[j, i] >= 5:
                ax.text(
                    i,
                    j,
                    f"{data[j, i]:.0f}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white" if data[j, i] > 50 else "black",
                )
    fig.colorbar(image, ax=ax, label="strain energy [%]")
    ax.set_xlabel("mode")
    ax.set_title("Modal strain-energy distribution")
    return _save(fig, path)


def plot_mode_shapes(modal, path, kinds=("shuffle", "clutch")) -> Path:
    """Mode shapes (own-shaft coordinates, largest component +1) of the named mode kinds."""
    fig, ax = plt.subplots(figsize=(9, 4))
    names = modal.inertia_names
    x = np.arange(len(names))
    for kind in kinds:
        r = modal.index_of(kind)
        if r is None:
            continue
        ax.plot(
            x,
            modal.shapes[:, r],
            "o-",
            label=f"{kind}: {modal.frequencies_hz[r]:.2f} Hz",
            color=_KIND_COLOURS.get(kind),
        )
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylabel("amplitude (own shaft) [-]")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)
