"""The authors' breadth-first flood fill of the kernel, exact under either edge rule.

The closed form (``kernel_regions``) is exact everywhere under the symmetric edge rule, but
not for probes in the two rows / columns next to the north and east edges under the authors'
rule (``kernel_regions.is_regular``). For those probes the kernel comes from this ring-by-ring
fill, which records for every cell the set of window slots whose maximum it takes (one pass
serves the hit and the miss kernel) and compresses the sets to at most 25 region labels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sourcetrack.trackers.kernel_regions import N_REGIONS, axis_range


@njit(cache=True)
def bfs_masks(
    iy: int,
    ix: int,
    authors: bool,
    masks: np.ndarray,
    state: np.ndarray,
    cur: np.ndarray,
    nxt: np.ndarray,
) -> tuple[int, int]:
    """The authors' ring-by-ring flood fill, recording sets instead of values.

    masks[r, c] gets the 9-bit set of window slots (a·3 + b, slot (a, b) = cell
    (r_lo + a, c_lo + b)) whose maximum the cell takes, so one pass serves every kernel with
    the same geometry (hit and miss). Neighbourhoods use ``axis_range`` (the authors' edge rule
    or symmetric clipping). Returns the window anchor (r_lo, c_lo). O(cells), no allocation.
    """
    ny, nx = masks.shape
    r_lo, r_hi = axis_range(iy, ny, 1, authors)
    c_lo, c_hi = axis_range(ix, nx, 1, authors)
    masks[:, :] = 0
    state[:, :] = 0  # 0 unseen, 1 open (next ring), 2 closed
    n = 0
    for r in range(r_lo, r_hi + 1):
        for c in range(c_lo, c_hi + 1):
            masks[r, c] = 1 << ((r - r_lo) * 3 + (c - c_lo))
            if r == iy and c == ix:
                state[r, c] = 2  # the vehicle's own cell never spreads
            else:
                state[r, c] = 1
                cur[n] = r * nx + c
                n += 1
    a, b = cur, nxt
    while n > 0:
        for k in range(n):
            state[a[k] // nx, a[k] % nx] = 2
        m = 0
        for k in range(n):
            r = a[k] // nx
            c = a[k] % nx
            src = masks[r, c]
            rl, rh = axis_range(r, ny, 1, authors)
            cl, ch = axis_range(c, nx, 1, authors)
            for rr in range(rl, rh + 1):
                for cc in range(cl, ch + 1):
                    s = state[rr, cc]
                    if s == 2:
                        continue
                    if s == 0:
                        masks[rr, cc] = src
                        state[rr, cc] = 1
                        b[m] = rr * nx + cc
                        m += 1
                    else:
                        masks[rr, cc] |= src
        a, b = b, a
        n = m
    return r_lo, c_lo


@njit(cache=True)
def mask_max(w: np.ndarray, m: int) -> float:
    """Max of the window slots in the 9-bit set m (0 for the empty set)."""
    best = 0.0
    for bit in range(9):
        if m & (1 << bit):
            v = w[bit // 3, bit % 3]
            if v > best:
                best = v
    return best


@njit(cache=True)
def mask_max_table(w: np.ndarray, table: np.ndarray) -> None:
    """table[m] = max of the window slots in the 9-bit set m, for every m."""
    for m in range(512):
        table[m] = mask_max(w, m)


@njit(cache=True)
def fill_from_masks(masks: np.ndarray, table: np.ndarray, out: np.ndarray) -> None:
    ny, nx = masks.shape
    for r in range(ny):
        for c in range(nx):
            out[r, c] = table[masks[r, c]]


@njit(cache=True)
def band_label_map(
    iy: int,
    ix: int,
    authors: bool,
    masks: np.ndarray,
    state: np.ndarray,
    cur: np.ndarray,
    nxt: np.ndarray,
    labels: np.ndarray,
    region_mask: np.ndarray,
) -> int:
    """Exact flood fill of a probe at (iy, ix), compressed to region labels 0..R−1.

    labels[r, c] is the region of each cell, region_mask[R] its 9-bit set of window slots
    (see ``bfs_masks``). Returns R (≤ 25: at most 16 occur in the authors' edge band).
    """
    bfs_masks(iy, ix, authors, masks, state, cur, nxt)
    ids = np.full(512, -1, dtype=np.int64)
    n_reg = 0
    ny, nx = masks.shape
    for r in range(ny):
        for c in range(nx):
            m = masks[r, c]
            if ids[m] < 0:
                if n_reg == N_REGIONS:
                    raise ValueError("more than 25 kernel regions")
                ids[m] = n_reg
                region_mask[n_reg] = m
                n_reg += 1
            labels[r, c] = ids[m]
    return n_reg


@njit(cache=True)
def mask_region_values(w: np.ndarray, region_mask: np.ndarray, n_reg: int, out: np.ndarray):
    """out[R] = max of the window slots of region R (``band_label_map``), R < n_reg."""
    for rg in range(n_reg):
        out[rg] = mask_max(w, region_mask[rg])


@njit(cache=True)
def multiply_normalise_labels(belief: np.ndarray, labels: np.ndarray, vals: np.ndarray) -> None:
    """belief ← belief · vals[labels] / Σ(...) in place."""
    ny, nx = belief.shape
    total = 0.0
    for r in range(ny):
        for c in range(nx):
            v = belief[r, c] * vals[labels[r, c]]
            belief[r, c] = v
            total += v
    inv = 1.0 / total
    for r in range(ny):
        for c in range(nx):
            belief[r, c] *= inv


@njit(cache=True)
def row_changes(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where one label map (ny, nx) changes along its rows: (start of each row's changes
    (ny + 1), their columns and new labels), row by row, columns ascending."""
    ny, nx = labels.shape
    row_start = np.zeros(ny + 1, dtype=np.int64)
    for r in range(ny):
        count = 0
        for c in range(1, nx):
            count += labels[r, c] != labels[r, c - 1]
        row_start[r + 1] = row_start[r] + count
    col = np.empty(row_start[ny], dtype=np.int64)
    new = np.empty(row_start[ny], dtype=np.int64)
    e = 0
    for r in range(ny):
        for c in range(1, nx):
            if labels[r, c] != labels[r, c - 1]:
                col[e] = c
                new[e] = labels[r, c]
                e += 1
    return row_start, col, new


@njit(cache=True)
def merge_row_changes(
    nx: int, row_starts: np.ndarray, offsets: np.ndarray, cols: np.ndarray, news: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The events of a stack of maps from each map's ``row_changes`` (map j's at
    ``offsets[j]`` in ``cols``/``news``, its row starts ``row_starts[j]``): (start of each
    row's events (ny + 1), and per event its column, map and new label), a row's events by
    column and, within a column, by map (a counting sort per row)."""
    nb = row_starts.shape[0]
    ny = row_starts.shape[1] - 1
    row_start = np.zeros(ny + 1, dtype=np.int64)
    for r in range(ny):
        count = 0
        for j in range(nb):
            count += row_starts[j, r + 1] - row_starts[j, r]
        row_start[r + 1] = row_start[r] + count
    total = row_start[ny]
    col = np.empty(total, dtype=np.int64)
    slot = np.empty(total, dtype=np.int64)
    new = np.empty(total, dtype=np.int64)
    per_col = np.empty(nx, dtype=np.int64)
    for r in range(ny):
        per_col[:] = 0
        for j in range(nb):
            for e in range(offsets[j] + row_starts[j, r], offsets[j] + row_starts[j, r + 1]):
                per_col[cols[e]] += 1
        pos = row_start[r]
        for c in range(nx):  # per_col[c] becomes the first position of column c
            n_c = per_col[c]
            per_col[c] = pos
            pos += n_c
        for j in range(nb):
            for e in range(offsets[j] + row_starts[j, r], offsets[j] + row_starts[j, r + 1]):
                p = per_col[cols[e]]
                col[p] = cols[e]
                slot[p] = j
                new[p] = news[e]
                per_col[cols[e]] = p + 1
    return row_start, col, slot, new


def label_events(
    labels: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the region labels of a stack of label maps (n, ny, nx) change along the rows.

    Returns (first label of each row and map (ny, n), start of each row's events (ny + 1),
    and per event its column, map and new label), the events of a row sorted by column (maps
    in order within a column): the runs of ``band_region_sums``. (``KernelWork.band_set``
    merges cached ``row_changes`` instead.)
    """
    parts = [row_changes(m) for m in labels]
    return (np.ascontiguousarray(labels[:, :, 0].T, dtype=np.int64),
            *merge_changes(labels.shape[2], parts))  # fmt: skip


def merge_changes(
    nx: int, parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``merge_row_changes`` of the maps whose ``row_changes`` are ``parts``."""
    sizes = [len(p[1]) for p in parts]
    offsets = np.zeros(len(parts) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(sizes)
    return merge_row_changes(
        nx, np.stack([p[0] for p in parts]), offsets,
        np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts]),
    )  # fmt: skip


@njit(cache=True)
def band_region_sums(
    q: np.ndarray,
    nb: int,
    first: np.ndarray,
    row_start: np.ndarray,
    col: np.ndarray,
    slot: np.ndarray,
    new: np.ndarray,
    acc: np.ndarray,
    cur: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[j, R] = Σ q over the cells of label R in map j (``label_events``' runs), for all
    ``nb`` maps at once.

    Each region's sum adds its cells in row-major order, as a cell-by-cell pass that adds
    q[r, c] to out[j, labels[j, r, c]] does (the same result to the bit), but each map's
    running sum stays in ``acc[j]`` while its label does not change, so a cell costs one
    vectorised add over the maps instead of one scattered update per map.
    """
    ny, nx = q.shape
    out[:nb, :] = 0.0
    for r in range(ny):
        for j in range(nb):
            cur[j] = first[r, j]
            acc[j] = out[j, cur[j]]
        e = row_start[r]
        e_end = row_start[r + 1]
        c = 0
        while True:
            c_next = col[e] if e < e_end else nx
            for cc in range(c, c_next):
                v = q[r, cc]
                for j in range(nb):
                    acc[j] += v
            if c_next == nx:
                break
            while e < e_end and col[e] == c_next:
                j = slot[e]
                out[j, cur[j]] = acc[j]
                cur[j] = new[e]
                acc[j] = out[j, cur[j]]
                e += 1
            c = c_next
        for j in range(nb):
            out[j, cur[j]] = acc[j]
