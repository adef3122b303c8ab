"""Figures of order tracking: colormaps with order lines and natural frequencies, order cuts.

Object-oriented matplotlib (``matplotlib.figure.Figure``, Agg canvas): no pyplot state, no
windows. Colormaps are rasterized (a vector pcolormesh of a long run is tens of MB); PNG by
default. The study's Figures 8/14 (colormaps) and 9/15 (3rd-order cuts) are what these draw.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from torsion.display import number


def _figure(width: float = 8.0, height: float = 5.0):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _amp_label(result, db: bool) -> str:
    amp = result.settings.get("amplitude", "peak")
    corr = result.settings.get("correction", "amplitude")
    unit = "dB re 1 rpm" if db else "rpm"
    return f"speed fluctuation, {amp} [{unit}] ({result.settings.get('window')}, {corr} corr.)"


def frequency_colormap(
    result,
    channel: str,
    path: str | Path,
    order_lines: Iterable[float] | None = None,
    natural_frequencies_hz: Iterable[float] = (),
    max_frequency_hz: float | None = None,
    db: bool | None = None,
) -> Path:
    """Frequency–rpm colormap of ``channel`` with order lines and natural-frequency lines."""
    ch = result.channels[channel]
    fmap = ch.frequency_map
    if fmap is None:
        raise ValueError(f"channel {channel!r} has no frequency map (tracked with maps=False)")
    db = result.settings.get("db", False) if db is None else db
    values = fmap.values(
        result.settings.get("amplitude", "peak"), result.settings.get("correction", "amplitude"), db
    )
    orders = sorted(set(order_lines or (3.0, 6.0, 9.0)) | set(ch.orders))
    rpm_max = float(np.max(fmap.rpm)) if len(fmap.rpm) else 1.0
    top = max_frequency_hz or min(fmap.axis[-1], 1.15 * max(orders) * rpm_max / 60.0)
    keep = fmap.axis <= top
    fig = _figure()
    ax = fig.add_subplot()
    if len(fmap.rpm):
        _mesh(fig, ax, fmap.rpm, fmap.axis[keep], values[:, keep], _amp_label(result, db), db)
        rpm = np.array([fmap.rpm.min(), fmap.rpm.max()])
        for o in orders:
            ax.plot(rpm, o * rpm / 60.0, "w--", lw=0.8)
            f_end = o * rpm[1] / 60.0
            if f_end <= top:
                ax.text(rpm[1], f_end, f" {o:g}", color="k", fontsize=8, va="center")
        for f in natural_frequencies_hz:
            ax.axhline(f, color="w", lw=0.8, ls=":")
            ax.text(rpm[0], f, f"{number(f)} Hz ", color="w", fontsize=8, va="bottom")
    ax.set_ylim(0, top)
    ax.set_xlabel(f"{result.reference} speed [rpm]")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title(
        f"{channel} — {result.run_name}: frame {fmap.frame_s[0]:.3f} s "
        f"(Δf {fmap.resolution:.2f} Hz), step {result.settings['rpm_step']:g} rpm"
    )
    return _save(fig, path)


def order_colormap(
    result,
    channel: str,
    path: str | Path,
    natural_frequencies_hz: Iterable[float] = (),
    max_order: float | None = None,
    db: bool | None = None,
) -> Path:
    """Order–rpm colormap of ``channel``; natural frequencies appear as ``order = 60 f / rpm``."""
    ch = result.channels[channel]
    omap = ch.order_map
    if omap is None:
        raise ValueError(f"channel {channel!r} has no order map (tracked with maps=False)")
    db = result.settings.get("db", False) if db is None else db
    values = omap.values(
        result.settings.get("amplitude", "peak"), result.settings.get("correction", "amplitude"), db
    )
    top = max_order or max(12.0, 1.5 * max(ch.orders or [3.0]))
    keep = omap.axis <= top
    fig = _figure()
    ax = fig.add_subplot()
    if len(omap.rpm):
        _mesh(fig, ax, omap.rpm, omap.axis[keep], values[:, keep], _amp_label(result, db), db)
        rpm = np.linspace(omap.rpm.min(), omap.rpm.max(), 200)
        for f in natural_frequencies_hz:
            ax.plot(rpm, 60.0 * f / rpm, "w:", lw=0.8)
    ax.set_ylim(0, top)
    ax.set_xlabel(f"{result.reference} speed [rpm]")
    ax.set_ylabel(f"order of {result.reference}")
    ax.set_title(
        f"{channel} — computed order tracking: {omap.frame_revolutions:g} rev blocks "
        f"(Δorder {omap.resolution:.3g})"
    )
    return _save(fig, path)


def order_cut_plot(result, order: float, path: str | Path, channels: Iterable[str] | None = None):
    """The cut of ``order`` for each channel against rpm, resonance marked (Figures 9, 15)."""
    fig = _figure()
    ax = fig.add_subplot()
    amp = result.settings.get("amplitude", "peak")
    method = ""
    for name in channels or result.channels:
        track = result.channels[name].orders.get(float(order))
        if track is None:
            continue
        method = track.method
        r = track.resonance
        label = name
        if np.isfinite(r.width_3db_rpm):  # a resonance standing out: say where and how much
            label += (
                f": {r.peak_amplitude_rpm:.1f} rpm at {r.critical_rpm:.0f} rpm "
                f"({r.frequency_hz:.1f} Hz)"
            )
        (line,) = ax.plot(track.rpm, track.amplitude_rpm, lw=1.2, label=label)
        if np.isfinite(r.width_3db_rpm):
            ax.plot([r.critical_rpm], [r.peak_amplitude_rpm], "o", color=line.get_color(), ms=4)
    ax.set_xlabel(f"{result.reference} speed [rpm]")
    ax.set_ylabel(f"order {order:g} speed fluctuation, {amp} [rpm]")
    ax.set_title(f"order {order:g} cut ({method}) — {result.run_name}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def clutch_relative_plot(result, path: str | Path) -> Path | None:
    """Relative speed fluctuation across the clutch damper against time, with its RMS."""
    if result.clutch_relative_speed_rpm is None:
        return None
    fig = _figure(8.0, 3.5)
    ax = fig.add_subplot()
    ax.plot(result.time_s, result.clutch_relative_speed_rpm, lw=0.5)
    rms = result.clutch_relative_rms_rpm
    for sign in (1, -1):
        ax.axhline(sign * rms, color="r", lw=0.8, ls="--")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("flywheel − gearbox_input [rpm]")
    ax.set_title(f"clutch relative speed fluctuation: RMS {rms:.2f} rpm — {result.run_name}")
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def write_tracking_plots(
    result, directory: str | Path, natural_frequencies_hz: Iterable[float] = ()
) -> list[Path]:
    """Every tracking figure as PNG in ``directory``: colormaps per channel, cuts per order."""
    from torsion.fileio import inside

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    natural = list(natural_frequencies_hz)
    written: list[Path] = []
    for name, ch in result.channels.items():
        if ch.frequency_map is not None:
            written.append(
                frequency_colormap(
                    result,
                    name,
                    inside(directory, f"{name}_frequency_map.png"),
                    natural_frequencies_hz=natural,
                )
            )
        if ch.order_map is not None:
            written.append(
                order_colormap(
                    result,
                    name,
                    inside(directory, f"{name}_order_map.png"),
                    natural_frequencies_hz=natural,
                )
            )
    orders = sorted({o for ch in result.channels.values() for o in ch.orders})
    for o in orders:
        written.append(order_cut_plot(result, o, directory / f"order_{o:g}_cut.png"))
    rel = clutch_relative_plot(result, directory / "clutch_relative_speed.png")
    if rel is not None:
        written.append(rel)
    return written


def _mesh(fig, ax, rpm, axis, values, label: str, db: bool) -> None:
    """A tracked map as a rasterized colormap (x rpm, y frequency or order) with its colour bar."""
    mesh = ax.pcolormesh(
        rpm, axis, values.T, shading="nearest", rasterized=True, cmap="jet", vmin=_floor(values, db)
    )
    fig.colorbar(mesh, ax=ax, label=label)


def _floor(values: np.ndarray, db: bool) -> float | None:
    finite = values[np.isfinite(values)]
    if not len(finite):
        return None
    if db:
        return float(np.max(finite) - 60.0)  # 60 dB of dynamic range
    return 0.0


def _save(fig, path: str | Path) -> Path:
    from torsion.fileio import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png")
    return path
