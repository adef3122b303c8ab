"""Figures of ``torsion optimize clutch`` (:mod:`calib.design`): the Pareto front of the
gearbox-input peak against the clutch relative RMS (colour: damper twist), and the map of the
simulated peak over the two design variables with the constraints' boundaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pareto_figure(result: dict):
    """Every simulated design (grey: infeasible), the front (joined), original and best."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    points = result["points"]
    bad = [p for p in points if not p["feasible"]]
    good = [p for p in points if p["feasible"]]
    if bad:
        ax.plot(
            [p["clutch_relative_rms_rpm"] for p in bad],
            [p["peak_rpm"] for p in bad],
            "x",
            color="0.6",
            label="simulated, violates a constraint",
        )
    if good:
        sc = ax.scatter(
            [p["clutch_relative_rms_rpm"] for p in good],
            [p["peak_rpm"] for p in good],
            c=[p["damper_twist_deg"] for p in good],
            cmap="viridis",
            s=22,
            label="simulated, feasible",
        )
        fig.colorbar(sc, ax=ax, label="largest damper twist [deg]")
    front = result["pareto"]
    if front:
        ax.plot(
            [p["clutch_relative_rms_rpm"] for p in front],
            [p["peak_rpm"] for p in front],
            "-",
            color="#c44e52",
            label="Pareto front",
        )
    for key, marker, label in (("before", "s", "original"), ("after", "*", "reported best")):
        s = result[key]
        ax.plot(s["clutch_relative_rms_rpm"], s["peak_rpm"], marker, color="k", ms=9, label=label)
    ax.set_xlabel("clutch relative speed RMS [rpm]")
    ax.set_ylabel("gearbox-input 3rd-order peak [rpm]")
    ax.set_title("clutch design: verified run-ups", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def map_figure(peak_map: dict, result: dict | None = None):
    """The simulated peak over the two variables; hatched where a constraint is violated, the
    stop and capacity boundaries as lines, original and best marked."""
    plt = _plt()
    x, y = np.asarray(peak_map["x"]), np.asarray(peak_map["y"])
    peak = np.asarray(peak_map["peak"], dtype=float)
    fig, ax = plt.subplots(figsize=(6.0, 4.6))
    mesh = ax.contourf(x, y, peak, levels=14, cmap="magma_r")
    fig.colorbar(mesh, ax=ax, label="gearbox-input 3rd-order peak, run-up [rpm]")
    for name, color in (("stop", "#1f77b4"), ("slip", "#2ca02c"), ("capacity", "#ff7f0e")):
        margin = np.asarray(peak_map.get(name, []), dtype=float)
        if margin.size and np.nanmin(margin) < 0 < np.nanmax(margin):
            ax.contour(x, y, margin, levels=[0.0], colors=color, linewidths=1.6)
            ax.plot([], [], color=color, label=f"{name} constraint boundary")
    worst = np.full_like(peak, -np.inf)
    for name in ("stop", "slip", "capacity"):
        margin = np.asarray(peak_map.get(name, np.full_like(peak, -1.0)), dtype=float)
        worst = np.maximum(worst, np.where(np.isfinite(margin), margin, 1.0))
    if np.nanmax(worst) > 0:
        top = float(np.nanmax(worst)) + 1.0
        ax.contourf(x, y, worst, levels=[0.0, top], colors="none", hatches=["//"])
    if result is not None:
        names = peak_map["names"]
        for key, marker, label in (("before", "s", "original"), ("after", "*", "reported best")):
            params = result["parameters"]
            field = "initial" if key == "before" else "value"
            ax.plot(
                params[names[0]]["display"][field],
                params[names[1]]["display"][field],
                marker,
                color="w",
                mec="k",
                ms=10,
                label=label,
                clip_on=False,
                zorder=5,
            )
    ax.set_xlabel(f"{peak_map['names'][0]} [{peak_map['units'][0]}]")
    ax.set_ylabel(f"{peak_map['names'][1]} [{peak_map['units'][1]}]")
    ax.set_title("verified peak over the design variables (hatched: infeasible)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def figure_png(fig) -> bytes:
    """``fig`` as PNG bytes, closed."""
    import io

    plt = _plt()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def write_figure(fig, path) -> Path:
    """``fig`` as a PNG at ``path`` (atomic), closed."""
    from torsion.fileio import write_atomic

    return write_atomic(path, figure_png(fig))
