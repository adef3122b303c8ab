"""Edge times refined by a least-squares fit through the samples around each crossing.

The Schmitt trigger (:mod:`ingest.edges`) times an edge by the linear interpolation of the two
samples that bracket the centre level. With additive noise on the pickup's voltage those two
samples carry all of the timing error. A magnetic pickup's signal crosses its centre level along
a smooth flank, so the samples on either side of the crossing (here up to ``WINDOW_FRACTION`` of
a tooth period each way) lie on one smooth curve: a cubic fitted to them by least squares and
solved for the centre level times the edge with the noise of every sample averaged.

* The window is symmetric about the crossing in tooth periods (the smaller of the intervals to
  the neighbouring edges, so a missing-tooth gap does not widen it), at most ``MAX_HALF_WIDTH``
  samples each way. Its width in periods follows the pulse shape, judged once on the first
  samples (:func:`flank_fraction`): 0.2 periods for a sine, less for a steeper pulse, and for a
  Hall sensor's square wave, whose flank is a sample or two, the linear time is kept.
* On a sine of the pickup's kind a cubic over ±0.2 periods leaves a bias below 10⁻⁴ samples;
  with the sample data's noise ×5 the timing signal-to-noise ratio rises by 5-7 dB.
* Noise that crosses the level more than once moves the linear time by a sample or more (about
  2 % of the edges at the sample data's noise ×5); the fit's root moves it back. A fit whose
  root leaves its window, or whose flank does not rise there, keeps the linear time.

``Issue 24``: the 3rd-order frequency of noisy wheels (8th gear) moved by up to 0.6 % with the
two-sample time; with the fit by at most 0.25 %.
"""

from __future__ import annotations

import numpy as np

from .lazy_jit import compiled

WINDOW_FRACTION = 0.2  # half-width of the fit window, in tooth periods
MAX_HALF_WIDTH = 32  # samples each way at most
FLANK_SHARE = 0.5  # the flank: samples within this share of the half-range about the centre
FLANK_SAMPLES = 8192  # the signal's shape is judged on this many first samples


def _projectors() -> np.ndarray:
    """``[k]``: the least-squares projector (4 x 2k, zero-padded) onto a cubic in
    ``u = i / k`` over the samples ``i = -k + 1 … k`` about the sample below a crossing."""
    out = np.zeros((MAX_HALF_WIDTH + 1, 4, 2 * MAX_HALF_WIDTH))
    for k in range(3, MAX_HALF_WIDTH + 1):  # 2k >= 6 samples: a cubic with noise to average
        u = np.arange(-k + 1, k + 1) / k
        out[k, :, : 2 * k] = np.linalg.pinv(np.vander(u, 4, increasing=True))
    return out


PROJECTORS = _projectors()


FAR = 2.0 * MAX_HALF_WIDTH / WINDOW_FRACTION  # the period of an edge without neighbours


BLOCK = 256  # edges fitted, then solved, then written together (refine_edges)
NEWTON_STEPS = 6  # at most
IN_STEP = 3  # of them taken for a block's edges together, without a branch (most need 3)


def _solve_block(fits, at, raw, start, m, first_index, roots, state, out):
    """The times of the block's edges ``start`` … ``start + m - 1`` from their cubics
    (``fits``, ``at``: see :func:`refine_edges`) and their linear times: ``IN_STEP`` Newton
    steps of every edge, all of them taken (no branch but the division's zero test, never
    taken: the chains of divisions of successive edges overlap), bookkept as the steps one by
    one would stop (the first step below 1e-9 gives the root, a
    flank not rising first ends it; ``state`` 1 and 0, 2 undecided), then each undecided
    edge's remaining steps and every edge's time. Not the signal's type: compiled once."""
    for jj in range(m):  # IN_STEP steps of every edge, bookkept as one by one (no branch)
        b0, b1, b2, b3, z = fits[0, jj], fits[1, jj], fits[2, jj], fits[3, jj], fits[4, jj]
        root = z
        done = False
        going = True  # neither stopped nor converged yet
        for _ in range(IN_STEP):
            f = b0 + z * (b1 + z * (b2 + z * b3))
            df = b1 + z * (2.0 * b2 + z * 3.0 * b3)
            rising = df > 0.0
            step = f / (df if rising else 1.0)
            z = z - step
            small = abs(step) < 1e-9
            take = going & rising & small
            root = z if take else root
            done = done | take
            going = going & rising & (not small)
        roots[0, jj], roots[1, jj] = root, z
        state[jj] = 1 if done else (2 if going else 0)
    for jj in range(m):
        j = start + jj
        c = raw[j]
        out[j] = c
        k = at[0, jj]
        if k == 0:
            continue
        ok = state[jj] == 1
        z = roots[0, jj]
        if state[jj] == 2:  # the steps after IN_STEP, one by one
            b0, b1, b2, b3, z = fits[0, jj], fits[1, jj], fits[2, jj], fits[3, jj], roots[1, jj]
            for _ in range(NEWTON_STEPS - IN_STEP):
                f = b0 + z * (b1 + z * (b2 + z * b3))
                df = b1 + z * (2.0 * b2 + z * 3.0 * b3)
                if not df > 0.0:
                    break
                step = f / df
                z -= step
                if abs(step) < 1e-9:
                    ok = True
                    break
        i0 = at[1, jj]
        # noise crossing the level twice moves the linear time by a sample or more: the fit
        # may move it back, within its window
        if ok and abs(z * k - (c - first_index - i0)) <= 0.5 * k + 1.0:
            out[j] = first_index + i0 + z * k


def refine_edges(x, first_index, centre, fraction, raw, n, before, projectors, out):
    """Refined edge times (in samples, absolute) of the first ``n`` of ``raw`` (linear times,
    absolute samples), from the buffer ``x`` whose first sample has absolute index
    ``first_index``; ``before`` is the edge before ``raw[0]`` (NaN: none). Each edge's local
    tooth period [samples] is the shorter of its intervals to its neighbours (one missing: the
    other; both: :data:`FAR`); ``fraction`` the window's half-width in periods (see
    :func:`flank_fraction`), ``projectors`` :data:`PROJECTORS`. An edge whose window is not
    whole in the buffer, or too narrow for a cubic, keeps its linear time.

    A block of edges at a time: their cubics, then (:func:`_solve_block`) their first Newton
    steps together, whose chains of divisions overlap, then each edge's last steps, if any,
    and its time: the numbers of one edge after the other
    (``tests/ingest/test_speed_kernels.py``)."""
    n_x = x.shape[0]
    fits = np.empty((5, BLOCK))  # each edge's cubic (in u = i / k) and linear time in u
    at = np.empty((2, BLOCK), dtype=np.int64)  # its half-width k (0: kept), sample below
    roots = np.empty((2, BLOCK))
    state = np.empty(BLOCK, dtype=np.int64)
    for start in range(0, n, BLOCK):
        m = min(BLOCK, n - start)
        for jj in range(m):  # the cubics
            j = start + jj
            c = raw[j]
            previous = before if j == 0 else raw[j - 1]
            following = raw[j + 1] if j + 1 < raw.shape[0] else np.nan
            gap_before, gap_after = c - previous, following - c
            # np.fmin: a missing neighbour (NaN) gives the other
            if gap_before != gap_before:
                period = gap_after
            elif gap_after != gap_after:
                period = gap_before
            else:
                period = gap_before if gap_before < gap_after else gap_after
            if not np.isfinite(period):
                period = FAR
            i0 = int(np.floor(c)) - first_index  # the sample below the crossing, in the buffer
            k = int(period * fraction + 0.5)
            if k > MAX_HALF_WIDTH:
                k = MAX_HALF_WIDTH
            if k < 3 or i0 - k + 1 < 0 or i0 + k >= n_x:
                at[0, jj] = 0
                for r in range(5):
                    fits[r, jj] = 0.0
                continue
            b0 = b1 = b2 = b3 = 0.0
            base = i0 - k + 1
            for i in range(2 * k):
                y = x[base + i] - centre
                b0 += projectors[k, 0, i] * y
                b1 += projectors[k, 1, i] * y
                b2 += projectors[k, 2, i] * y
                b3 += projectors[k, 3, i] * y
            fits[0, jj], fits[1, jj], fits[2, jj], fits[3, jj] = b0, b1, b2, b3
            fits[4, jj] = (c - first_index - i0) / k
            at[0, jj], at[1, jj] = k, i0
        _solve_block(fits, at, raw, start, m, first_index, roots, state, out)
    return out


def flank_fraction(x: np.ndarray, centre: float, limits: tuple | None = None) -> float:
    """Half-width of the fit window in tooth periods for this signal's pulse shape.

    The share of samples within ``FLANK_SHARE`` of the half-range (1st-99th percentile) about the
    centre measures how much of a period the flanks take: a third for a sine, whose fit window
    is then ``WINDOW_FRACTION`` (0.2 periods); a steep pulse (a Hall sensor's square wave) has
    next to none, and its edges keep the linear time. ``limits``: the head's 1st and 99th
    percentiles when known (the adaptive trigger's start takes them from the same samples)."""
    head = np.asarray(x[:FLANK_SAMPLES], dtype=np.float64)
    if len(head) < 16:
        return 0.0
    low, high = np.percentile(head, [1.0, 99.0]) if limits is None else limits
    half = 0.5 * float(high - low)
    if not half > 0:
        return 0.0
    share = float(np.mean(np.abs(head - centre) < FLANK_SHARE * half))
    return min(WINDOW_FRACTION, WINDOW_FRACTION * share * 3.0)


READY_AFTER = 8 * MAX_HALF_WIDTH  # samples: an edge whose next edge has not come by then is fitted


class EdgeRefiner:
    """Streaming :func:`refine_edges`: the linear edge times of each chunk in, refined ones out.

    It keeps the samples an edge's window still needs (at most ``READY_AFTER`` plus a window)
    and the edges still waiting for their next edge (the period of the edge after a
    missing-tooth gap is the interval after it)."""

    def __init__(self):
        self._tail = np.empty(0)
        self._tail_first = 0
        self._pending = np.empty(0)
        self._before = np.nan  # the last edge handed out (its linear time)
        self.fraction: float | None = None  # the window in periods, from the first samples

    def feed(self, chunk: np.ndarray, first_index: int, centre: float, edges: np.ndarray):
        """Refined times [samples] of the edges now complete; ``chunk`` starts at absolute
        sample ``first_index``, right after the previous chunk; ``edges`` are its linear times."""
        if self.fraction is None:
            self.fraction = flank_fraction(chunk, centre)
        if len(self._tail):
            buffer, first = np.concatenate((self._tail, chunk)), self._tail_first
        else:
            buffer, first = chunk, first_index
        raw = np.concatenate((self._pending, edges))
        end = first + len(buffer)
        if len(raw) == 0:
            self._keep(buffer, first, end - MAX_HALF_WIDTH - 2)
            return raw
        # the ready edges, a prefix (time order): their windows whole in the buffer
        # (floor(edge) + MAX_HALF_WIDTH + 1 < end), and the next edge come or, for the last,
        # READY_AFTER samples
        n = int(np.searchsorted(raw, end - MAX_HALF_WIDTH - 1, side="left"))
        if n == len(raw) and not np.floor(raw[-1]) + READY_AFTER < end:
            n -= 1
        done = self._refine(buffer, first, centre, raw, n)
        self._pending = raw[n:]
        if n:
            self._before = float(raw[n - 1])
        start = np.floor(self._pending[0]) - MAX_HALF_WIDTH - 1 if len(self._pending) else end
        self._keep(buffer, first, min(start, end - MAX_HALF_WIDTH - 2))
        return done

    def finish(self, centre: float) -> np.ndarray:
        """The edges still pending, refined with the samples there are."""
        raw, self._pending = self._pending, np.empty(0)
        return self._refine(self._tail, self._tail_first, centre, raw, len(raw))

    def _refine(self, buffer, first, centre, raw, n):
        """The first ``n`` edges of ``raw`` refined in ``buffer`` (first sample ``first``)."""
        if n == 0:
            return np.empty(0)
        out = np.empty(n)
        compiled(refine_edges, (_solve_block,))(
            buffer,
            first,
            float(centre),
            self.fraction or 0.0,
            np.ascontiguousarray(raw, dtype=np.float64),
            n,
            float(self._before),
            PROJECTORS,
            out,
        )
        return out

    def _keep(self, buffer, first, start):
        start = int(max(start, first))
        self._tail = buffer[start - first :].copy()
        self._tail_first = start
