"""The order map and order cut as the data arrives: one column per completed rpm increment.

When the reference speed completes an increment of ``step_rpm`` (rising or falling),
:class:`OrderColumns` takes the last ``revolutions`` revolutions of the reference shaft,
resamples each channel's speed at ``SAMPLES_PER_REV`` equal steps of the reference angle (by
cubic spline, as the offline order map does) and takes its spectrum over that whole number of
revolutions (rectangular window: engine order
``k`` falls on line ``k × revolutions`` exactly, no leakage for a stationary order; a peak
amplitude in rpm, ``2 |X| / N``). That column is the order map's, and its value at each
configured order is the short-window order cut.

Latency of the cut: the estimate stands for the middle of its window, half of ``revolutions``
revolutions before the increment completed (at 1000 rpm and 8 revolutions: 240 ms) — the
stated filter window, :meth:`OrderColumns.window_latency_s` — plus the processing time, plus
``hold_s`` of data: a column is taken once every channel's speed has reached its time.

The columns do not depend on how the data arrived (its chunking, or which source was ahead
when): where they are is found on the reference's samples, every one looked at once from the
ring's first, each level a mean over one whole revolution behind it; what they hold is taken
when the data stream (the session's watermark) has passed them by ``hold_s``, longer than any
channel's speed lags its data, so every channel's speed over the window is there. A channel
whose speed does not cover a column's window is left out of it (not clipped). What does vary
with the chunking is the speeds themselves, by their windows' ends (``docs/live.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAMPLES_PER_REV = 64  # orders up to 32 (the map shows up to max_order)


@dataclass
class OrderColumn:
    time_s: float  # when the increment completed [s] (data time)
    rpm: float  # the increment's reference speed [rpm]
    orders: np.ndarray  # the map's order axis
    amplitude_rpm: dict  # channel -> amplitude per order [rpm, peak]
    cut_rpm: dict  # channel -> {order: amplitude [rpm, peak]}


class OrderColumns:
    def __init__(
        self,
        reference: str,
        orders=(3.0,),
        step_rpm: float = 25.0,
        revolutions: int = 8,
        max_order: float = 12.0,
        hold_s: float = 0.75,
    ):
        self.reference, self.orders = reference, tuple(float(o) for o in orders)
        self.hold_s = float(hold_s)
        self._pending: list[tuple[float, float]] = []  # (time, rpm) of columns not yet taken
        self.step_rpm, self.revolutions, self.max_order = (
            float(step_rpm),
            int(revolutions),
            max_order,
        )
        self._last_bin: int | None = None
        self._seen_s: float | None = None  # the last reference sample looked at

    @staticmethod
    def window_latency_s(rpm: float, revolutions: int) -> float:
        return 0.5 * revolutions * 60.0 / max(rpm, 1.0)

    def update(self, rings: dict, now_s: float, final: bool = False) -> list[OrderColumn]:
        """The columns whose time the data (``now_s``, the watermark) has passed by ``hold_s``
        (``final``: all found). A column each time the reference's mean over its last
        revolution has moved a whole ``step_rpm`` from the last column's speed (the order's own
        fluctuation, 40 rpm at the resonance, does not make columns back and forth). Every
        sample since the last call is looked at, so the columns are the same however the data
        arrives (a jump of several increments between two calls gives a column at each, when
        its speed was reached)."""
        self._find(rings, now_s)
        columns = []
        while self._pending and (final or self._pending[0][0] <= now_s - self.hold_s):
            at_s, at_rpm = self._pending.pop(0)
            column = self._column(rings, at_s, at_rpm)
            if column is not None:
                columns.append(column)
        return columns

    def _find(self, rings: dict, now_s: float) -> None:
        """The columns' times and speeds among the reference's samples up to ``now_s`` not
        looked at yet, into ``_pending``."""
        ref = rings.get(self.reference)
        if ref is None or ref.first_index is None:
            return
        starting = self._seen_s is None
        # from the ring's first sample; after, 1 s before the last one looked at (a whole
        # revolution down to 60 rpm) for the first new sample's mean
        since = ref.first_index / ref.rate_hz if starting else self._seen_s
        t, rpm = ref.span(since - (0.0 if starting else 1.0), now_s)
        good = np.isfinite(rpm)
        t, rpm = t[good], rpm[good]
        if len(rpm) < 8:
            return
        one_rev = np.maximum(1, (ref.rate_hz * 60.0 / np.maximum(rpm, 60.0)).astype(np.int64))
        index = np.arange(len(rpm))
        first = np.maximum(0, index + 1 - one_rev)
        total = np.concatenate(([0.0], np.cumsum(rpm)))
        level = (total[index + 1] - total[first]) / (index + 1 - first)
        if starting:  # the first sample with a whole revolution behind it starts the bins
            whole = np.flatnonzero(index + 1 >= one_rev)
            if not len(whole):
                return
            i = int(whole[0])
            self._last_bin = int(np.floor(level[i] / self.step_rpm))
            i += 1
        else:
            i = int(np.searchsorted(t, since, side="right"))  # the first sample not looked at
        while i < len(level):
            # the next sample a whole step from the last column's bin centre (vectorised: the
            # bin changes only at a column)
            far = np.abs(level[i:] - (self._last_bin + 0.5) * self.step_rpm) >= self.step_rpm
            if not far.any():
                break
            i += int(np.argmax(far))
            self._last_bin = here = int(np.floor(level[i] / self.step_rpm))
            self._pending.append((float(t[i]), here * self.step_rpm))
            i += 1
        self._seen_s = float(t[-1])

    def _column(self, rings: dict, now_s: float, at_rpm: float) -> OrderColumn | None:
        ref = rings[self.reference]
        seconds = self.revolutions * 60.0 / max(at_rpm, 100.0) * 1.5 + 0.1
        t, w = ref.span(now_s - seconds, now_s)
        if len(t) < 16 or not np.all(np.isfinite(w)):
            return None
        angle = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) / 60.0 / ref.rate_hz)))
        if angle[-1] < self.revolutions:
            return None
        n = self.revolutions * SAMPLES_PER_REV
        targets = angle[-1] - self.revolutions + np.arange(n) / SAMPLES_PER_REV
        at_t = np.interp(targets, angle, t)
        line = np.arange(n // 2 + 1) / self.revolutions  # engine orders
        keep = line <= self.max_order
        from torsion.dsp import interpolate

        amplitudes, cuts = {}, {}
        for name, ring in rings.items():
            tc, vc = ring.span(t[0], t[-1])
            if len(tc) < 16 or not np.all(np.isfinite(vc)):
                continue
            if tc[0] > at_t[0] + 0.5 / ring.rate_hz or tc[-1] < at_t[-1] - 0.5 / ring.rate_hz:
                continue  # the channel's speed does not cover the window: left out
            # a cubic spline through the time samples at the instants of equal reference angle
            # (as the offline order map resamples; linear interpolation lost 0.8 % at order 6)
            position = np.clip((at_t - tc[0]) * ring.rate_hz, 0.0, len(tc) - 1.0)
            x = interpolate.CubicSpline(np.arange(len(tc), dtype=float), vc)(position)
            spectrum = 2.0 * np.abs(np.fft.rfft(x - x.mean())) / n
            amplitudes[name] = spectrum[keep]
            cuts[name] = {
                o: float(spectrum[round(o * self.revolutions)])
                for o in self.orders
                if round(o * self.revolutions) < len(spectrum)
            }
        return OrderColumn(float(now_s), float(at_rpm), line[keep], amplitudes, cuts)
