"""arCTIc's watermarks for many strips at once: :mod:`detector.cti`'s readout batched.

The same transcription as :class:`detector.cti._Watermarks` (arCTIc's
``TrapManagerInstantCapture``), its state held as (n_slots, S) arrays, every strip
advanced by the same transfer: each strip's branch is taken by masks, and every sum runs
in arCTIc's order (:func:`ordered_sum`), so each strip comes out to the bit as the
one-strip loop gives it (tests/detector/test_cti.py). Worth it from a few tens of strips
(:data:`detector.cti.BATCHED_FROM_STRIPS`; benchmarks/ageing.py).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from detector.cti import Trap, Well


def ordered_sum(terms: np.ndarray) -> np.ndarray:
    """Column sums (w, S) -> (S,) added from row 0 down, as arCTIc's loops add them (a
    cumulative sum is sequential; ``np.sum``'s pairwise order can differ in the last bit)."""
    return np.cumsum(terms, axis=0)[-1]


class BatchWatermarks:
    """The trap states of S strips' current pixels: watermark volumes and fills, (n_slots,
    S) arrays, the index of each strip's first active watermark and their count.

    The inactive slots are kept as arCTIc keeps them (its results depend on them in one
    branch: a partial capture below the first active watermark).
    """

    def __init__(self, traps: tuple[Trap, ...], well: Well, n_strips: int, n_slots: int):
        self.density = tuple(t.density_per_pixel for t in traps)
        self.empty_prob = tuple(1.0 - math.exp(-(1.0 / t.release_timescale_transfers) * 1.0)
                                for t in traps)
        self.well = well
        self.n_strips, self.n_slots = n_strips, n_slots
        self.slot = np.arange(n_slots)[:, None]
        self.first = np.zeros(n_strips, np.int64)
        self.n_active = np.zeros(n_strips, np.int64)
        self.vol = np.zeros((n_slots, n_strips))
        self.fill = [np.zeros((n_slots, n_strips)) for _ in traps]
        self.store()

    def store(self) -> None:
        self.saved = (self.first.copy(), self.n_active.copy(), self.vol.copy(),
                      [f.copy() for f in self.fill])

    def restore(self) -> None:
        first, n_active, vol, fill = self.saved
        self.first, self.n_active = first.copy(), n_active.copy()
        self.vol, self.fill = vol.copy(), [f.copy() for f in fill]

    def _width(self) -> int:
        """Slots any strip can touch now: up to its first inactive one, one more for a shift."""
        return min(self.n_slots, int((self.first + self.n_active).max()) + 2)

    def _active(self, w: int) -> np.ndarray:
        s = self.slot[:w]
        return (s >= self.first) & (s < self.first + self.n_active)

    def trapped(self) -> np.ndarray:
        """Electrons the traps hold now, (S,): sum over watermarks of sum_k f_k v."""
        w = self._width()
        total = self.fill[0][:w]
        for f in self.fill[1:]:
            total = total + f[:w]
        return ordered_sum(np.where(self._active(w), total * self.vol[:w], 0.0))

    def release(self) -> np.ndarray:
        """Electrons released this dwell, (S,): fill f of species k loses f (1 - e^(-1/tau_k))."""
        w = self._width()
        act = self._active(w)
        this = None
        for f, p in zip(self.fill, self.empty_prob, strict=True):
            view = f[:w]
            frac = view * p
            this = frac if this is None else this + frac
            np.copyto(view, view - frac, where=act)
        return ordered_sum(np.where(act, this * self.vol[:w], 0.0))

    def cloud(self, n_electrons: np.ndarray) -> np.ndarray:
        """:meth:`detector.cti.Well.cloud_fractional_volume` of each strip's cloud, its power
        by Python's float pow (libm's, as the one-strip loop: numpy's SIMD power may differ
        in the last bit)."""
        well = self.well
        frac = (n_electrons - well.well_notch_depth_e) \
            / (well.full_well_depth_e - well.well_notch_depth_e)
        frac = np.minimum(np.maximum(frac, 0.0), 1.0)
        beta = well.well_fill_power
        volume = np.array([x ** beta for x in frac.tolist()])
        return np.where(n_electrons <= 0.0, 0.0, volume)

    def capture(self, n_free: np.ndarray) -> np.ndarray:
        """Electrons captured, (S,), by the empty traps below each cloud's volume (all of
        them, or a fraction ``enough`` of each when the cloud has fewer electrons)."""
        cloud = self.cloud(n_free)
        w = self._width()
        act, s = self._active(w), self.slot[:w]
        cum = np.cumsum(np.where(act, self.vol[:w], 0.0), axis=0)
        hit = act & (cum > cloud)
        above = np.where(hit.any(axis=0), hit.argmax(axis=0), self.first + self.n_active)
        below = np.concatenate([np.zeros((1, self.n_strips)), cum[:-1]], axis=0)
        top = np.where(s == above, cloud, cum)
        empty = None
        for f, d in zip(self.fill, self.density, strict=True):
            e = (d - f[:w]) * 1.0
            empty = e if empty is None else empty + e
        span = (s >= self.first) & (s <= above)
        n_captured = ordered_sum(np.where(span, empty * (top - below), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            enough = np.where(n_captured != 0.0, np.abs(n_free / n_captured), np.inf)
        live = cloud != 0.0
        full = live & (enough >= 1.0)
        part = live & ~(enough >= 1.0)
        strips = np.arange(self.n_strips)
        if full.any():
            self._fill_full(np.flatnonzero(full), cloud, above, cum[above, strips], w)
        if part.any():
            self._fill_partly(np.flatnonzero(part), cloud, above, below[above, strips],
                              enough, w)
        return np.where(live, n_captured * np.where(part, enough, 1.0), 0.0)

    def _put(self, r: np.ndarray, slot: np.ndarray, vol: np.ndarray,
             fill: list[np.ndarray] | None) -> None:
        """Strips ``r``: the watermark at ``slot`` (one per strip) gets ``vol``, ``fill``."""
        self.vol[slot, r] = vol
        if fill is not None:
            for f, v in zip(self.fill, fill, strict=True):
                f[slot, r] = v

    def _full(self, r: np.ndarray) -> list[np.ndarray]:
        return [np.full(len(r), d) for d in self.density]

    def _shift_up(self, r: np.ndarray, lo: np.ndarray, w: int) -> None:
        """Strips ``r``: watermarks lo .. end - 1 move up one slot (slot lo keeps its own)."""
        if len(r) == 0:
            return
        s = self.slot[:w]
        move = (s > lo) & (s <= self.first[r] + self.n_active[r])
        for a in (self.vol, *self.fill):
            sub = a[:w, r]
            a[:w, r] = np.where(move, np.roll(sub, 1, axis=0), sub)

    def _cases(self, r: np.ndarray, above: np.ndarray):
        """Strips ``r`` by arCTIc's branch: no watermark yet, the cloud within the first,
        above them all, within a later one."""
        first, n, a = self.first[r], self.n_active[r], above[r]
        none = n == 0
        lowest = ~none & (a == first)
        top = ~none & ~lowest & (a == first + n)
        return r[none], r[lowest], r[top], r[~none & ~lowest & ~top]

    def _step_down(self, r: np.ndarray, w: int) -> None:
        """Strips ``r``: room for a new lowest watermark, at first - 1 (first > 0) or by
        shifting the others up one slot (first = 0)."""
        at0, down = r[self.first[r] == 0], r[self.first[r] > 0]
        self.first[down] -= 1
        self._shift_up(at0, self.first[at0], w)

    def _fill_full(self, r, cloud, above, total, w) -> None:
        """Every trap below the cloud filled (``enough`` >= 1): arCTIc's four branches."""
        none, lowest, top, mid = self._cases(r, above)
        self._put(none, np.zeros(len(none), np.int64), cloud[none], self._full(none))
        self.n_active[none] += 1
        self._step_down(lowest, w)
        self.n_active[lowest] += 1
        self._put(lowest, self.first[lowest], cloud[lowest], self._full(lowest))
        self.vol[self.first[lowest] + 1, lowest] -= cloud[lowest] - 0.0
        self.first[top] = above[top] - 1
        self._put(top, self.first[top], cloud[top], self._full(top))
        self.n_active[top] = 1
        self.vol[above[mid], mid] = total[mid] - cloud[mid]
        self.n_active[mid] += self.first[mid] - above[mid] + 1
        self.first[mid] = above[mid] - 1
        self._put(mid, self.first[mid], cloud[mid], self._full(mid))

    def _blend(self, r: np.ndarray, lo: np.ndarray, hi: np.ndarray, enough: np.ndarray,
               w: int) -> None:
        """Strips ``r``: the fills of watermarks lo .. hi become f (1 - enough) + enough rho."""
        if len(r) == 0:
            return
        s = self.slot[:w]
        span = (s >= lo) & (s <= hi)
        e = enough[r]
        for f, d in zip(self.fill, self.density, strict=True):
            sub = f[:w, r]
            f[:w, r] = np.where(span, sub * (1.0 - e) + e * d, sub)

    def _fill_partly(self, r, cloud, above, below, enough, w) -> None:
        """A fraction ``enough`` < 1 of each trap below the cloud filled: the four branches."""
        none, lowest, top, mid = self._cases(r, above)
        self._put(none, np.zeros(len(none), np.int64), cloud[none],
                  [d * enough[none] for d in self.density])
        self.n_active[none] += 1
        self._step_down(lowest, w)
        self._put(lowest, self.first[lowest], cloud[lowest], None)
        self._blend(lowest, self.first[lowest], self.first[lowest], enough, w)
        self.vol[self.first[lowest] + 1, lowest] -= cloud[lowest] - 0.0
        self.n_active[lowest] += 1
        self._put(top, above[top], cloud[top] - below[top],
                  [enough[top] * d for d in self.density])
        self._blend(top, self.first[top], self.first[top] + self.n_active[top] - 1, enough, w)
        self.n_active[top] += 1
        self._shift_up(mid, above[mid], w)
        self._put(mid, above[mid], cloud[mid] - below[mid], None)
        self.vol[above[mid] + 1, mid] -= self.vol[above[mid], mid]
        self._blend(mid, self.first[mid], above[mid], enough, w)
        self.n_active[mid] += 1


def clock_strips(strips: np.ndarray, wm: BatchWatermarks, matrix: np.ndarray,
                 store: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strips (n_rows, S), row 0 nearest the output, read out in place, each through its
    own traps; returns them with the electrons the traps held at the start of the passes
    (restored states) and at their ends, (S,) each (:func:`detector.cti._clock_strip`)."""
    n_passes, n_rows = matrix.shape
    mult = matrix.tolist()
    restored = np.zeros(strips.shape[1])
    left = np.zeros(strips.shape[1])
    for e in range(n_passes):
        wm.restore()
        restored += wm.trapped()
        for row in range(n_rows):
            m = mult[e][row]
            if m == 0:
                continue
            released = wm.release()
            net = released - wm.capture(strips[row] + 0.0 + released)
            strips[row] += net * m * 1.0
            if store[e, row]:
                wm.store()
        left += wm.trapped()
    return strips, restored, left
