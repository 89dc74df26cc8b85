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

from sourcetrack.errors import WorkError
from sourcetrack.grid import Grid
from sourcetrack.trackers.flood_fill import (
    band_label_map,
    closed_form_labels,
    mask_region_values,
    multiply_normalise_labels,
)
from sourcetrack.trackers.kernel_regions import (
    N_REGIONS,
    axis_range,
    is_regular,
    offset_labels,
    propagate,
    update_closed_form,
    window_centre,
    window_values,
)

# Flood fills of edge-band probes depend only on the grid shape, the rule and the cell: computed
# once per process and shared by every tracker (≤ 2·(nx + ny) cells × ny·nx bytes).
_BAND_CACHE: dict[tuple[int, int, bool, int, int], tuple[np.ndarray, np.ndarray, int]] = {}


# The window centre of each cached flood fill and the label of each closed-form region around
# it (``flood_fill.closed_form_labels``).
_CLOSED_FORM: dict[tuple[int, int, bool, int, int], tuple[int, int, np.ndarray]] = {}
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
    the region map of cand[j] (``band_label_map``); ``centre[j]``: the (iy, ix) its window
    is centred on, and ``region_label[j, R]``: the label of closed-form region R around it
    (−1: none on the grid), so that its region sums come from the prefix tables
    (``candidate_regions.prepare_band``).
    """

    cand: np.ndarray
    labels: np.ndarray
    masks: np.ndarray
    n_reg: np.ndarray
    centre: np.ndarray
    region_label: np.ndarray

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
        maps = [self.band_map(int(cand_iy[k]), int(cand_ix[k])) for k in band_k]
        forms = [self._closed_form(int(cand_iy[k]), int(cand_ix[k])) for k in band_k]
        entry = BandSet(
            np.array(band_k, dtype=np.int64),
            np.stack([m[0] for m in maps]),
            np.stack([m[1] for m in maps]),
            np.array([m[2] for m in maps], dtype=np.int64),
            np.array([f[:2] for f in forms], dtype=np.int64).reshape(len(band_k), 2),
            np.stack([f[2] for f in forms]),
        )  # fmt: skip
        for a in entry.__dict__.values():
            a.flags.writeable = False
        while _BAND_SETS and _band_set_bytes + entry.nbytes > BAND_SET_BUDGET_BYTES:
            _, old = _BAND_SETS.popitem(last=False)
            _band_set_bytes -= old.nbytes
        _BAND_SETS[key] = entry
        _band_set_bytes += entry.nbytes
        return entry

    def _closed_form(self, iy: int, ix: int) -> tuple[int, int, np.ndarray]:
        """(centre row, centre column, label of each closed-form region around the centre) of
        the flood fill of band cell (iy, ix); cached per process."""
        g = self.grid
        key = (g.ny, g.nx, self.authors, iy, ix)
        hit = _CLOSED_FORM.get(key)
        if hit is None:
            cy = window_centre(iy, g.ny, self.authors)
            cx = window_centre(ix, g.nx, self.authors)
            region_label = np.empty(N_REGIONS, dtype=np.int64)
            if not closed_form_labels(
                self.band_map(iy, ix)[0], cy, cx, self.offset_labels, region_label
            ):
                raise WorkError(
                    f"the flood fill of edge-band cell ({iy}, {ix}) on a {g.ny} x {g.nx} grid "
                    "is not a union of closed-form regions (see sourcetrack/trackers/"
                    "flood_fill.py)"
                )
            region_label.flags.writeable = False
            hit = _CLOSED_FORM[key] = (cy, cx, region_label)
        return hit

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
