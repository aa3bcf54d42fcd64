"""Charge-transfer inefficiency: arCTIc's instant-capture trap model, in numpy and Python.

A linear CCD reads its strip out through its own pixels: the charge of pixel i passes
through every pixel between it and the output, and traps in those pixels (created by
displacement damage) capture some of it and release it later, into the pixels behind:
a trail away from the readout end. This module is a transcription of arCTIc's
(Massey et al. 2014, MNRAS 439, 887; arCTIc 2.x, ``arcticpy`` 2.6, its ``src/cti.cpp``,
``roe.cpp``, ``trap_managers.cpp``) standard readout of one phase with instant-capture
traps, so that the same strip and traps give the same trail (``tests/detector/test_cti.py``
checks it against arcticpy, or its committed reference when arcticpy is not importable:
arcticpy 2.6 pins numpy < 2, which this project cannot take; tools/arctic_reference.py).

What is transcribed: one phase, one dwell per transfer, instant-capture traps uniform
in the well's volume, the volume-driven fill of the well
(:meth:`Well.cloud_fractional_volume`), exponential release, express passes, a prescan
offset, traps emptied between strips. What is not: multi-phase clocking, slow-capture
and continuum traps, charge injection, trap pumping, overscan, watermark pruning (arCTIc
prunes watermarks holding < 1e-10 e- every 20 transfers, for speed; here no watermark is
pruned, which is the exact model: the difference is below 1e-9 e- per pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from detector.cti_batch import BatchWatermarks, clock_strips

#: From how many strips :func:`cti_ledger` reads them out together rather than one by one
#: (where the batch overtakes the loop: benchmarks/ageing.py, docs/benchmarks.md).
BATCHED_FROM_STRIPS = 32
#: Strips read out together (a batch's state: BATCH_STRIPS x (n_pixels + 1) x 4 floats).
BATCH_STRIPS = 1024


@dataclass(frozen=True)
class Trap:
    """One instant-capture trap species.

    Attributes
    ----------
    density_per_pixel : traps per pixel (of the strip's CCD)
    release_timescale_transfers : e-folding time of release, in dwell times (one dwell
        per pixel-to-pixel transfer)
    """

    density_per_pixel: float
    release_timescale_transfers: float


@dataclass(frozen=True)
class Well:
    """How a charge cloud fills a pixel's potential well (arCTIc's ``CCDPhase``).

    Attributes
    ----------
    full_well_depth_e : electrons that fill the whole volume
    well_notch_depth_e : electrons held in a notch of no volume (never trapped)
    well_fill_power : beta of the power law below
    """

    full_well_depth_e: float
    well_notch_depth_e: float = 0.0
    well_fill_power: float = 0.58

    def cloud_fractional_volume(self, n_electrons: float) -> float:
        """The fraction of the well's volume that ``n_electrons`` reach.

        Notes
        -----
        V(n) = clamp((n - d_notch) / (FW - d_notch), 0, 1)^beta, and 0 for n <= 0.
        """
        if n_electrons <= 0.0:
            return 0.0
        frac = (n_electrons - self.well_notch_depth_e) \
            / (self.full_well_depth_e - self.well_notch_depth_e)
        return min(max(frac, 0.0), 1.0) ** self.well_fill_power


@dataclass(frozen=True)
class CtiModel:
    """A CCD's charge transfer: traps, well, readout geometry and express.

    Attributes
    ----------
    traps : the trap species (all instant capture)
    well : the well's fill
    readout_end : ``"last"``: the output is beyond pixel n - 1 (pixel i takes n - i
        transfers); ``"first"``: beyond pixel 0 (pixel i takes i + 1)
    prescan_pixels : transfers every pixel makes besides (the serial register's prescan)
    express : how many times each transfer's effect is computed (arCTIc's express; 0:
        every transfer, the exact and slowest; k: k passes, each multiplied up)
    """

    traps: tuple[Trap, ...]
    well: Well
    readout_end: str = "last"
    prescan_pixels: int = 0
    express: int = 5

    @property
    def is_null(self) -> bool:
        """True when no trap holds any density: the readout leaves the charge as it is."""
        return all(t.density_per_pixel == 0.0 for t in self.traps)


def express_matrix(n_rows: int, express: int, offset: int = 0) -> np.ndarray:
    """arCTIc's express multipliers, (n_passes, n_rows): how many transfers each pass of
    row ``i`` (0 nearest the output) stands for.

    Notes
    -----
    With N = n_rows + offset transfers for the farthest row and E = min(express or N, N)
    passes, M = N / E; pass e of the row at transfer index j (1 .. N) stands for
    clamp(j - e M, 0, M) transfers, the first ``offset`` columns (prescan, not in the
    image) dropped. Every row's multipliers sum to its own number of transfers.
    """
    n_transfers = n_rows + offset
    express = n_transfers if express == 0 else min(express, n_transfers)
    max_multiplier = n_transfers / express
    j = np.arange(1, n_transfers + 1, dtype=np.float64)
    m = j[None, :] - np.arange(express, dtype=np.float64)[:, None] * max_multiplier
    m = np.clip(m, 0.0, max_multiplier)
    return m[:, offset:]


def store_matrix(matrix: np.ndarray) -> np.ndarray:
    """Where arCTIc stores the trap states for the next express pass: the row before the
    next pass's first non-zero multiplier, (n_passes, n_rows) bool."""
    n_passes, n_rows = matrix.shape
    store = np.zeros(matrix.shape, bool)
    for e in range(n_passes - 1):
        row = 0
        while row < n_rows - 1 and not matrix[e + 1, row + 1] > 0.0:
            row += 1
        store[e, row] = True
    return store


class _Watermarks:
    """The trap states of one pixel as arCTIc keeps them: watermark volumes and fills.

    A literal transcription of ``TrapManagerInstantCapture`` (fixed arrays, the index of
    the first active watermark and their count), because arCTIc's results depend on
    inactive slots in one branch (a partial capture below the first active watermark).
    """

    def __init__(self, traps: tuple[Trap, ...], well: Well, n_slots: int):
        self.density = [t.density_per_pixel for t in traps]
        self.empty_prob = [1.0 - math.exp(-(1.0 / t.release_timescale_transfers) * 1.0)
                           for t in traps]
        self.well = well
        self.n_slots = n_slots
        self.reset()
        self.store()

    def reset(self) -> None:
        self.first, self.n_active = 0, 0
        self.vol = [0.0] * self.n_slots
        self.fill = [[0.0] * len(self.density) for _ in range(self.n_slots)]

    def store(self) -> None:
        self.saved = (self.first, self.n_active, list(self.vol), [list(f) for f in self.fill])

    def restore(self) -> None:
        first, n_active, vol, fill = self.saved
        self.first, self.n_active = first, n_active
        self.vol, self.fill = list(vol), [list(f) for f in fill]

    def trapped(self) -> float:
        """Electrons the traps hold now: sum over watermarks of sum_k f_k v."""
        total = 0.0
        for i in range(self.first, self.first + self.n_active):
            total += sum(self.fill[i]) * self.vol[i]
        return total

    def release(self) -> float:
        """Electrons released this dwell: fill f of species k loses f (1 - e^(-1/tau_k))."""
        n_released = 0.0
        for i in range(self.first, self.first + self.n_active):
            this, fills = 0.0, self.fill[i]
            for k, p in enumerate(self.empty_prob):
                frac = fills[k] * p
                this += frac * 1.0
                fills[k] -= frac
            n_released += this * self.vol[i]
        return n_released

    def _index_above(self, cloud: float) -> int:
        cumulative = 0.0
        for i in range(self.first, self.first + self.n_active):
            cumulative += self.vol[i]
            if cumulative > cloud:
                return i
        return self.first + self.n_active

    def capture(self, n_free: float) -> float:
        """Electrons captured by the empty traps below the cloud's volume (all of them, or
        a fraction ``enough`` of each when the cloud has fewer electrons than that)."""
        cloud = self.well.cloud_fractional_volume(n_free)
        if cloud == 0.0:
            return 0.0
        above = self._index_above(cloud)
        n_captured, nxt = 0.0, 0.0
        for i in range(self.first, above + 1):
            cumulative = nxt
            nxt += self.vol[i]
            top = cloud if i == above else nxt
            this = 0.0
            for k, d in enumerate(self.density):
                this += (d - self.fill[i][k]) * 1.0
            n_captured += this * (top - cumulative)
        enough = abs(n_free / n_captured) if n_captured != 0.0 else math.inf
        if enough >= 1.0:
            self._fill_full(cloud, above)
            return n_captured
        self._fill_partly(cloud, above, enough)
        return n_captured * enough

    def _shift_up(self, lo: int) -> None:
        for i in range(self.first + self.n_active - 1, lo - 1, -1):
            self.vol[i + 1] = self.vol[i]
            self.fill[i + 1] = list(self.fill[i])

    def _fill_full(self, cloud: float, above: int) -> None:
        full = list(self.density)
        if self.n_active == 0:
            self.vol[0] = cloud - 0.0
            self.fill[0] = full
            self.n_active += 1
        elif above == self.first:
            if self.first > 0:
                self.first -= 1
            else:
                self._shift_up(self.first)
            self.n_active += 1
            self.vol[self.first] = cloud - 0.0
            self.fill[self.first] = full
            self.vol[self.first + 1] -= cloud - 0.0
        elif above == self.first + self.n_active:
            self.first = above - 1
            self.vol[self.first] = cloud - 0.0
            self.fill[self.first] = full
            self.n_active = 1
        else:
            total = 0.0
            for i in range(self.first, above + 1):
                total += self.vol[i]
            self.vol[above] = total - cloud
            self.n_active += self.first - above + 1
            self.first = above - 1
            self.vol[self.first] = cloud - 0.0
            self.fill[self.first] = full

    def _blend(self, i: int, enough: float) -> None:
        self.fill[i] = [f * (1.0 - enough) + enough * d
                        for f, d in zip(self.fill[i], self.density, strict=True)]

    def _fill_partly(self, cloud: float, above: int, enough: float) -> None:
        if self.n_active == 0:
            self.vol[0] = cloud - 0.0
            self.fill[0] = [d * enough for d in self.density]
            self.n_active += 1
        elif above == self.first:
            if self.first > 0:
                self.first -= 1
            else:
                self._shift_up(self.first)
            self.vol[self.first] = cloud - 0.0
            self._blend(self.first, enough)
            self.vol[self.first + 1] -= cloud - 0.0
            self.n_active += 1
        elif above == self.first + self.n_active:
            below = 0.0
            for i in range(self.first, above):
                below += self.vol[i]
            self.vol[above] = cloud - below
            self.fill[above] = [enough * d for d in self.density]
            for i in range(self.first, self.first + self.n_active):
                self._blend(i, enough)
            self.n_active += 1
        else:
            self._shift_up(above)
            below = 0.0
            for i in range(self.first, above):
                below += self.vol[i]
            self.vol[above] = cloud - below
            self.vol[above + 1] -= self.vol[above]
            for i in range(self.first, above + 1):
                self._blend(i, enough)
            self.n_active += 1


def _clock_strip(strip: list[float], wm: _Watermarks, matrix: np.ndarray,
                 store: np.ndarray) -> tuple[list[float], float, float]:
    """One strip (row 0 nearest the output) read out through one set of traps; returns
    it with the electrons the traps held at the start of the passes (restored states)
    and at their ends."""
    n_passes, n_rows = matrix.shape
    mult = matrix.tolist()
    restored = left = 0.0
    for e in range(n_passes):
        wm.restore()
        restored += wm.trapped()
        for row in range(n_rows):
            m = mult[e][row]
            if m == 0:
                continue
            n_free = strip[row]
            released = wm.release()
            net = released - wm.capture(n_free + 0.0 + released)
            strip[row] += net * m * 1.0
            if store[e, row]:
                wm.store()
        left += wm.trapped()
    wm.reset()
    wm.store()
    return strip, restored, left


def cti_ledger(charge_e: np.ndarray, model: CtiModel, batched: bool | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`add_cti` with its charge ledger: (strips, restored_e, left_e).

    ``restored_e`` (...,): electrons the traps held when each express pass began (a
    pass starts from the traps' state stored in the previous one); ``left_e`` (...,):
    what they held when each pass ended (released after the strip has left, so lost).
    ``batched``: read the strips out together (:mod:`detector.cti_batch`) or one after
    another (:func:`_clock_strip`); the same numbers to the bit, the batch faster from
    :data:`BATCHED_FROM_STRIPS` strips (the default: by the count).
    """
    x = np.asarray(charge_e, dtype=np.float64)
    if model.is_null:
        zero = np.zeros(x.shape[:-1])
        return x.copy(), zero, zero.copy()
    flat = x.reshape(-1, x.shape[-1])
    if model.readout_end == "last":
        flat = flat[:, ::-1]
    n_strips, n_rows = flat.shape
    matrix = express_matrix(n_rows, model.express, model.prescan_pixels)
    store = store_matrix(matrix)
    n_slots = n_rows + model.prescan_pixels + 1
    if batched if batched is not None else n_strips >= BATCHED_FROM_STRIPS:
        out, restored, left = _clock_batches(flat, model, matrix, store, n_slots)
    else:
        wm = _Watermarks(model.traps, model.well, n_slots)
        runs = [_clock_strip(row.tolist(), wm, matrix, store) for row in flat]
        out = np.array([r[0] for r in runs]).reshape(flat.shape)
        restored, left = np.array([r[1] for r in runs]), np.array([r[2] for r in runs])
    if model.readout_end == "last":
        out = out[:, ::-1]
    return out.reshape(x.shape), restored.reshape(x.shape[:-1]), left.reshape(x.shape[:-1])


def _clock_batches(flat: np.ndarray, model: CtiModel, matrix: np.ndarray, store: np.ndarray,
                   n_slots: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strips (S, n_rows), row 0 nearest the output, read out :data:`BATCH_STRIPS` at a
    time by :func:`detector.cti_batch.clock_strips`."""
    n_strips = flat.shape[0]
    out = np.empty(flat.shape)
    restored, left = np.zeros(n_strips), np.zeros(n_strips)
    for lo in range(0, n_strips, BATCH_STRIPS):
        part = slice(lo, min(lo + BATCH_STRIPS, n_strips))
        strips = flat[part].T.copy()                 # (n_rows, S): read out in place
        wm = BatchWatermarks(model.traps, model.well, strips.shape[1], n_slots)
        trailed, restored[part], left[part] = clock_strips(strips, wm, matrix, store)
        out[part] = trailed.T
    return out, restored, left


def add_cti(charge_e: np.ndarray, model: CtiModel) -> np.ndarray:
    """The strips after readout through the traps: CTI trails away from the readout.

    Parameters
    ----------
    charge_e : (..., n_pixels) float
        Electrons per pixel before readout; each strip (last axis) is read out alone,
        its traps empty at the start (arCTIc's ``empty_traps_between_columns``).
    model : CtiModel

    Returns
    -------
    (..., n_pixels) float64
        Electrons read out. A null model (no trap density) returns the input unchanged.

    Notes
    -----
    Each transfer of a cloud of n electrons through a pixel: the traps' fills f_k (per
    watermark of volume v) release f_k (1 - exp(-1/tau_k)); the cloud, now n' = n +
    released, fills the volume V(n') (:meth:`Well.cloud_fractional_volume`) and captures
    sum_k (rho_k - f_k) over the watermarks below V (rho_k the density), all of it or, if
    n' is less, the fraction n' / captured of each. The net is returned to the cloud.
    With express E, the effect of each transfer is computed in E passes, multiplied by
    the transfers each pass stands for (:func:`express_matrix`). With express = 0 (each
    transfer once) every electron moves between the strip and the traps, so sum(out) =
    sum(in) + R - L exactly, R the electrons the traps held as each pass began (arCTIc
    restores each pass's traps from a state stored in the previous pass: those electrons
    are counted again) and L what they held as each pass ended (lost); :func:`cti_ledger`
    returns both. R is not 0 even for a lone packet (its trail meets traps restored
    after the packet passed), so arCTIc's readout gains charge where R > L (the
    rendered strip of tests/detector: +356 e- of 2.4e6 e-). With express k > 0 the
    multiplied passes balance only approximately.
    """
    return cti_ledger(charge_e, model)[0]


def transfer_dn(signal_dn: np.ndarray, model: CtiModel | None,
                gain_e_per_dn: float) -> np.ndarray:
    """A noise-free signal (DN above bias, float32) after the readout: in electrons (x the
    gain) through :func:`add_cti`, back to DN, float32. No model: the same array."""
    if model is None:
        return signal_dn
    e = add_cti(np.asarray(signal_dn, np.float64) * gain_e_per_dn, model)
    return (e / gain_e_per_dn).astype(np.float32)
