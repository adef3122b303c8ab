"""The posterior's corner plot: every free parameter's marginal and every pair's joint density.

Read from a calibration folder's ``posterior_samples.npz`` (``torsion calibrate --posterior``,
:mod:`calib.posterior`) and ``calibration.json`` (the display units and the fitted values).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def load_posterior(folder) -> dict | None:
    """``{"names", "samples" (display units), "units", "fit" (display)}`` of a calibration
    folder's posterior, or None when it has none."""
    folder = Path(folder)
    path = folder / "posterior_samples.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        samples = np.asarray(data["samples"], dtype=float)
        names = [str(n) for n in data["names"]]
    units, fit = [], []
    try:
        result = json.loads((folder / "calibration.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        result = {}
    parameters = result.get("parameters", {})
    scale = np.ones(len(names))
    for j, name in enumerate(names):
        entry = parameters.get(name, {})
        shown = entry.get("display") or {}
        value, display = entry.get("value"), shown.get("value")
        if value and display:
            scale[j] = float(display) / float(value)
        units.append(shown.get("unit") or entry.get("unit") or "")
        fit.append(float(display) if display is not None else np.nan)
    return {"names": names, "samples": samples * scale, "units": units, "fit": fit}


def corner_figure(samples, names, units=(), fit=(), bins: int = 40):
    """A matplotlib figure: histograms on the diagonal (the 2.5/50/97.5 % quantiles marked),
    2-D densities below it, the least-squares fit as a cross where given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = np.asarray(samples, dtype=float)
    n = samples.shape[1]
    size = max(2.2 * n, 3.0)
    fig, axes = plt.subplots(n, n, figsize=(size, size), squeeze=False)
    labels = [
        f"{name} [{unit}]" if unit else name
        for name, unit in zip(names, units or [""] * n, strict=False)
    ]
    for i in range(n):
        for j in range(n):
            ax = axes[i, j]
            if j > i:
                ax.set_visible(False)
                continue
            if i == j:
                x = samples[:, i]
                ax.hist(x, bins=bins, color="#4c72b0", histtype="stepfilled", alpha=0.8)
                for q in np.percentile(x, [2.5, 50, 97.5]):
                    ax.axvline(q, color="k", lw=0.8, ls="--" if q != np.median(x) else "-")
                ax.set_yticks([])
            else:
                ax.hist2d(samples[:, j], samples[:, i], bins=bins, cmap="Blues", rasterized=True)
                if len(fit) == n and np.isfinite(fit[i]) and np.isfinite(fit[j]):
                    ax.plot(fit[j], fit[i], "x", color="#c44e52", ms=8, mew=2)
            if i == n - 1:
                ax.set_xlabel(labels[j], fontsize=8)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(labels[i], fontsize=8)
            elif j > 0:
                ax.set_yticklabels([])
            ax.tick_params(labelsize=7)
    fig.suptitle("posterior of the free parameters (x: least-squares fit)", fontsize=9)
    fig.tight_layout()
    return fig


def write_corner(folder, path) -> Path | None:
    """The corner plot of ``folder``'s posterior as a PNG at ``path`` (None: no posterior)."""
    post = load_posterior(folder)
    if post is None:
        return None
    import io

    import matplotlib.pyplot as plt

    from torsion.fileio import write_atomic

    fig = corner_figure(post["samples"], post["names"], post["units"], post["fit"])
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return write_atomic(path, buffer.getvalue())


def corner_png(folder) -> bytes | None:
    """The corner plot as PNG bytes (for the report and the recording), None without one."""
    post = load_posterior(folder)
    if post is None:
        return None
    import io

    import matplotlib.pyplot as plt

    fig = corner_figure(post["samples"], post["names"], post["units"], post["fit"])
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()
