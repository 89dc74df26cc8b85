"""The kernel update of one probe in preallocated buffers: closed form or exact flood fill.

``KernelWork`` is what a tracker holds per grid. For each probe it fills the 3 × 3 window and
then takes the closed form (``kernel_regions``) where it is exact, or the exact flood fill
(``flood_fill``) in the authors' edge band, whose region maps it caches per process. The hot
paths allocate nothing.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.trackers.flood_fill import (
    band_label_map,
    mask_region_values,
    merge_changes,
    multiply_normalise_labels,
    row_changes,
)
from sourcetrack.trackers.kernel_regions import (
    N_REGIONS,
    axis_range,
    is_regular,
    offset_labels,
    propagate,
    update_closed_form,
    window_values,
)

# Flood fills of edge-band probes depend only on the grid shape, the rule and the cell: computed
# once per process and shared by every tracker (≤ 2·(nx + ny) cells × ny·nx bytes).
_BAND_CACHE: dict[tuple[int, int, bool, int, int], tuple[np.ndarray, np.ndarray, int]] = {}


# Where each cached flood fill's labels change along its rows (``flood_fill.row_changes``).
_ROW_CHANGES: dict[tuple[int, int, bool, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_OFFSET_LABELS: dict[tuple[int, int], np.ndarray] = {}


def _offset_labels(ny: int, nx: int) -> np.ndarray:
    """``kernel_regions.offset_labels`` of a grid shape, computed once per process (read-only:
    (2·ny − 1)·(2·nx − 1) bytes)."""
    table = _OFFSET_LABELS.get((ny, nx))
    if table is None:
        table = offset_labels(ny, nx)
        table.flags.writeable = False
        _OFFSET_LABELS[(ny, nx)] = table
    return table


@dataclass(frozen=True)
class BandSet:
    """The edge-band candidates of one boat cell and their exact flood fills (read-only).

    ``cand``: their indices in the candidate list; ``labels[j]``, ``masks[j]``, ``n_reg[j]``:
    the region map of cand[j] (``band_label_map``); the rest: where the labels change along
    the rows (``flood_fill.label_events``), for ``band_region_sums``.
    """

    cand: np.ndarray
    labels: np.ndarray
    masks: np.ndarray
    n_reg: np.ndarray
    first: np.ndarray
    row_start: np.ndarray
    col: np.ndarray
    slot: np.ndarray
    new: np.ndarray

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.__dict__.values())


# The band sets of the boat cells (see ``KernelWork.band_set``): a pure function of the grid,
# the rule, the candidate window, the land and the boat's cell, kept per process up to a byte
# budget (oldest first out) so that a decision in the band only looks them up.
BAND_SET_BUDGET_BYTES = 64 * 2**20
_BAND_SETS: OrderedDict[tuple, BandSet] = OrderedDict()
_band_set_bytes = 0


class KernelWork:
    """Preallocated buffers for kernels on one grid (the hot paths allocate nothing)."""

    def __init__(self, grid: Grid, authors: bool) -> None:
        self.grid = grid
        self.authors = bool(authors)
        ny, nx = grid.shape
        self.w = np.zeros((3, 3))
        self.vals = np.zeros(N_REGIONS)
        self.kernel = np.zeros((ny, nx))
        self.masks = np.zeros((ny, nx), dtype=np.int32)
        self.state = np.zeros((ny, nx), dtype=np.int8)
        self.cur = np.zeros(ny * nx, dtype=np.int64)
        self.nxt = np.zeros(ny * nx, dtype=np.int64)
        self.offset_labels = _offset_labels(ny, nx)  # closed-form region of every offset
        self.x0, self.y0, self.cell_m = grid.x0, grid.y0, grid.cell_m

    def band_map(self, iy: int, ix: int) -> tuple[np.ndarray, np.ndarray, int]:
        """(labels, region masks, region count) of the exact flood fill of cell (iy, ix)."""
        g = self.grid
        key = (g.ny, g.nx, self.authors, iy, ix)
        hit = _BAND_CACHE.get(key)
        if hit is None:
            labels = np.empty(g.shape, dtype=np.int8)
            region_mask = np.zeros(N_REGIONS, dtype=np.int32)
            n_reg = band_label_map(
                iy, ix, self.authors, self.masks, self.state, self.cur, self.nxt, labels,
                region_mask,
            )  # fmt: skip
            labels.flags.writeable = False
            hit = _BAND_CACHE[key] = (labels, region_mask, n_reg)
        return hit

    def band_set(
        self, key: tuple, cand_iy: np.ndarray, cand_ix: np.ndarray, regular: np.ndarray
    ) -> BandSet:
        """The ``BandSet`` of the edge-band candidates: those whose ``regular`` flag (one per
        candidate in ``cand_iy``/``cand_ix``) is False.

        ``key`` must determine the candidates (the caller's grid, rule, window, land and boat
        cell); a later call with the same key returns the cached set and ignores the other
        arguments (so the band's indices are found only on a miss: ≈ 3 µs per decision).
        """
        global _band_set_bytes
        hit = _BAND_SETS.get(key)
        if hit is not None:
            _BAND_SETS.move_to_end(key)
            return hit
        band_k = np.flatnonzero(~np.asarray(regular, dtype=np.bool_))
        g = self.grid
        maps, changes = [], []
        for k in band_k:
            iy, ix = int(cand_iy[k]), int(cand_ix[k])
            maps.append(self.band_map(iy, ix))
            cell_key = (g.ny, g.nx, self.authors, iy, ix)
            ch = _ROW_CHANGES.get(cell_key)
            if ch is None:
                ch = _ROW_CHANGES[cell_key] = row_changes(maps[-1][0])
            changes.append(ch)
        labels = np.stack([m[0] for m in maps])
        masks = np.stack([m[1] for m in maps])
        n_reg = np.array([m[2] for m in maps], dtype=np.int64)
        first = np.ascontiguousarray(labels[:, :, 0].T, dtype=np.int64)
        entry = BandSet(np.array(band_k, dtype=np.int64), labels, masks, n_reg, first,
                        *merge_changes(g.nx, changes))  # fmt: skip
        for a in entry.__dict__.values():
            a.flags.writeable = False
        while _BAND_SETS and _band_set_bytes + entry.nbytes > BAND_SET_BUDGET_BYTES:
            _, old = _BAND_SETS.popitem(last=False)
            _band_set_bytes -= old.nbytes
        _BAND_SETS[key] = entry
        _band_set_bytes += entry.nbytes
        return entry

    def window(
        self, x: float, y: float, iy: int, ix: int, hit: bool, ideal: float, sigma: float
    ) -> bool:
        """Fill ``self.w`` for a probe at (x, y) in cell (iy, ix); return ``regular``.

        Regular: the window is the virtual 3 × 3 block centred on the cell (w[Δr + 1, Δc + 1]);
        otherwise (edge band) it is anchored at the rule's window start (``axis_range``).
        """
        g = self.grid
        regular = is_regular(iy, ix, g.ny, g.nx, self.authors)
        if regular:
            r_lo, r_hi, c_lo, c_hi = iy - 1, iy + 1, ix - 1, ix + 1
        else:
            r_lo, r_hi = axis_range(iy, g.ny, 1, self.authors)
            c_lo, c_hi = axis_range(ix, g.nx, 1, self.authors)
        window_values(
            x, y, iy, ix, r_lo, r_hi, c_lo, c_hi, g.ny, g.nx, g.x0, g.y0, g.cell_m,
            hit, ideal, sigma, self.w,
        )  # fmt: skip
        return regular

    def full_kernel(
        self, x: float, y: float, iy: int, ix: int, hit: bool, ideal: float, sigma: float
    ) -> np.ndarray:
        """Whole-grid kernel (unnormalised) into ``self.kernel``; returns it (a view)."""
        if self.window(x, y, iy, ix, hit, ideal, sigma):
            propagate(self.w, iy, ix, self.vals, self.kernel)
        else:
            labels, region_mask, n_reg = self.band_map(iy, ix)
            mask_region_values(self.w, region_mask, n_reg, self.vals)
            self.kernel[:] = self.vals[labels]
        return self.kernel

    def update(
        self,
        belief: np.ndarray,
        x: float,
        y: float,
        iy: int,
        ix: int,
        hit: bool,
        ideal: float,
        sigma: float,
    ) -> None:
        """belief ← belief · K / Σ belief · K in place for the probe's kernel K."""
        if not update_closed_form(
            belief, x, y, iy, ix, hit, ideal, sigma, self.authors, self.x0, self.y0,
            self.cell_m, self.w, self.vals, self.offset_labels,
        ):  # fmt: skip
            self.window(x, y, iy, ix, hit, ideal, sigma)
            labels, region_mask, n_reg = self.band_map(iy, ix)
            mask_region_values(self.w, region_mask, n_reg, self.vals)
            multiply_normalise_labels(belief, labels, self.vals)
