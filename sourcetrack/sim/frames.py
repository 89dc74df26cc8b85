"""Import the paper's ParaView/OpenFOAM CSV frames into a :class:`PlumeField`.

The authors exported one CSV per simulated second (``output_<i>.csv``) in two layouts: the cell
centres of the 5 m grid (scenarios a, b) and the mesh points of the same grid in two z layers
(scenario c). Rows are mapped to cells by their coordinates, never by row order, and every frame
is validated, so a damaged export fails loudly instead of shifting the plume.

Point layout: ParaView's point values are its cell-to-point interpolation (each point the mean of
the cells that share it: 4 inside, 2 on an edge, 1 at a corner; both z layers equal). Checked on
the data: scenario c's points equal that average of scenario a's cell field shifted by the source
offset, to the 5 printed digits. So by default (``point_cells="invert"``) the cell values are
recovered by least squares through that averaging (well conditioned; the fit residual is checked
and a point set that is not such an average is rejected). ``point_cells="corner_mean"`` takes the
mean of each cell's corners instead, which smooths twice (scenario c's peak drops from 8.17 to
4.48 and moves one cell downstream).

Speed: the frames are parsed with pandas' C reader (≈ 3 ms per 10 302-row frame here; numpy's
``loadtxt`` is several times slower) and the coordinate → cell mapping is computed once and
reused for as long as the coordinate columns stay identical. Tar archives are read as a stream
(``tarfile`` mode ``r|*``), never extracted to disk.
"""

from __future__ import annotations

import io
import re
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.sim.plume import PlumeField

_NAME = re.compile(r"(?:^|/)output_(\d+)\.csv$")
_COLUMNS = ("Points:0", "Points:1", "Points:2", "T")
_FRAME_INTERVAL_S = 1.0
_COORD_TOL = 1e-3  # fraction of a cell: how far a coordinate may sit from a centre/corner
_FIT_TOL = 1e-3  # relative residual above which points are not ParaView cell-to-point averages
PointCells = Literal["invert", "corner_mean"]


@dataclass
class _Mapping:
    """How the rows of one coordinate set land on the grid (valid while coordinates repeat)."""

    coords: np.ndarray  # (nrows, 3) the coordinates this mapping was built from
    layout: str  # "centres" or "points"
    order: np.ndarray  # centres: flat cell index per row; points: flat node index per row
    layers: int  # points: rows per node (z layers); centres: 1


def _frame_index(name: str) -> int | None:
    m = _NAME.search(name)
    return int(m.group(1)) if m else None


def _parse(data: bytes, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates (nrows, 3) and T (nrows,) of one CSV; InputError on any malformation."""
    end = data.find(b"\n")
    header_line = (data if end < 0 else data[:end]).decode("utf-8", "replace").strip()
    header = [h.strip().strip('"') for h in header_line.split(",")]
    missing = [c for c in _COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"missing column(s) {', '.join(missing)} (header: {header_line!r})", path=where
        )
    cols = [header.index(c) for c in _COLUMNS]
    try:
        df = pd.read_csv(
            io.BytesIO(data),
            engine="c",
            usecols=cols,
            dtype=np.float64,
            skip_blank_lines=True,
        )
    except (ValueError, pd.errors.ParserError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"not a numeric CSV frame ({first})", path=where) from None
    # usecols yields the columns in file order; put them back in _COLUMNS order.
    in_file_order = sorted(cols)
    arr = df.to_numpy(dtype=np.float64)[:, [in_file_order.index(c) for c in cols]]
    if arr.shape[0] == 0:
        raise InputError("frame has no data rows", path=where)
    if not np.isfinite(arr).all():
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0]) + 2
        raise InputError(f"empty or non-finite value on line {bad}", path=where)
    return arr[:, :3], arr[:, 3]


def _build_mapping(
    coords: np.ndarray, grid: Grid, shift: tuple[float, float], where: str
) -> _Mapping:
    """Detect the layout from the coordinates and map every row to a cell or mesh node."""
    fx = (coords[:, 0] - shift[0] - grid.x0) / grid.cell_m
    fy = (coords[:, 1] - shift[1] - grid.y0) / grid.cell_m
    nrows = coords.shape[0]
    near_centre = (np.abs(fx - 0.5 - np.round(fx - 0.5)) < _COORD_TOL) & (
        np.abs(fy - 0.5 - np.round(fy - 0.5)) < _COORD_TOL
    )
    near_node = (np.abs(fx - np.round(fx)) < _COORD_TOL) & (np.abs(fy - np.round(fy)) < _COORD_TOL)
    if near_centre.all():
        ix = np.round(fx - 0.5).astype(np.int64)
        iy = np.round(fy - 0.5).astype(np.int64)
        if nrows != grid.nx * grid.ny:
            raise InputError(
                f"cell-centre frame has {nrows} rows, expected {grid.nx * grid.ny} "
                f"({grid.nx} x {grid.ny} cells)",
                path=where,
            )
        if ix.min() < 0 or ix.max() >= grid.nx or iy.min() < 0 or iy.max() >= grid.ny:
            raise InputError("cell centre outside the workspace", path=where)
        flat = iy * grid.nx + ix
        counts = np.bincount(flat, minlength=grid.nx * grid.ny)
        if not (counts == 1).all():
            k = int(np.argmax(counts != 1))
            raise InputError(
                f"cell (ix={k % grid.nx}, iy={k // grid.nx}) appears {counts[k]} times "
                "(each cell must appear exactly once)",
                path=where,
            )
        return _Mapping(coords.copy(), "centres", flat, 1)
    if near_node.all():
        ix = np.round(fx).astype(np.int64)
        iy = np.round(fy).astype(np.int64)
        mx, my = grid.nx + 1, grid.ny + 1
        if ix.min() < 0 or ix.max() > grid.nx or iy.min() < 0 or iy.max() > grid.ny:
            raise InputError("mesh point outside the workspace", path=where)
        flat = iy * mx + ix
        counts = np.bincount(flat, minlength=mx * my)
        layers = int(counts[0])
        if layers < 1 or not (counts == layers).all() or nrows != layers * mx * my:
            raise InputError(
                f"mesh-point frame has {nrows} rows, expected {mx} x {my} points in equal z "
                f"layers (e.g. {2 * mx * my} for two), each point once per layer",
                path=where,
            )
        return _Mapping(coords.copy(), "points", flat, layers)
    raise InputError(
        "coordinates are neither all cell centres nor all mesh points of the "
        f"{grid.nx} x {grid.ny} grid of {grid.cell_m:g} m (after shifting by {shift})",
        path=where,
    )


def cell_to_point_operator(nx: int, ny: int) -> sp.csr_matrix:
    """ParaView's cell-to-point average on an ``nx`` × ``ny`` cell grid, as a sparse matrix.

    Rows are the ``(ny+1)·(nx+1)`` points (x fastest), columns the cells (x fastest); each point
    is the mean of the 1, 2 or 4 cells that share it.
    """
    jy, jx = np.divmod(np.arange((ny + 1) * (nx + 1)), nx + 1)
    rows, cols, cnt = [], [], np.zeros(jy.size)
    for dy in (-1, 0):
        for dx in (-1, 0):
            cy, cx = jy + dy, jx + dx
            ok = (cy >= 0) & (cy < ny) & (cx >= 0) & (cx < nx)
            rows.append(np.flatnonzero(ok))
            cols.append((cy * nx + cx)[ok])
            cnt += ok
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    m = sp.csr_matrix((1.0 / cnt[r], (r, c)), shape=(jy.size, nx * ny))
    return m


def _node_values(values: np.ndarray, mapping: _Mapping, grid: Grid) -> np.ndarray:
    """Point values per mesh node (x fastest), averaged over the z layers."""
    nodes = np.bincount(mapping.order, weights=values, minlength=(grid.nx + 1) * (grid.ny + 1))
    nodes /= mapping.layers
    return nodes


def _corner_mean(nodes: np.ndarray, grid: Grid) -> np.ndarray:
    n2 = nodes.reshape(grid.ny + 1, grid.nx + 1)
    return 0.25 * (n2[:-1, :-1] + n2[:-1, 1:] + n2[1:, :-1] + n2[1:, 1:])


def _invert_points(nodes: np.ndarray, grid: Grid, wheres: list[str]) -> np.ndarray:
    """Cell fields (k, ny, nx) whose cell-to-point average best fits ``nodes`` (npoints, k).

    One sparse factorisation and one multi-right-hand-side solve for all frames; a frame whose
    fit residual is not at print-rounding level is rejected, naming its file.
    """
    avg = cell_to_point_operator(grid.nx, grid.ny)
    lu = spl.splu((avg.T @ avg).tocsc())
    cells = lu.solve(np.asfortranarray(avg.T @ nodes))
    resid = np.abs(avg @ cells - nodes).max(axis=0)
    scale = np.abs(nodes).max(axis=0)
    bad = np.flatnonzero(resid > _FIT_TOL * scale + 1e-12)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"mesh-point values are not a cell-to-point average of a cell field (residual "
            f"{resid[k]:.3g} of max {scale[k]:.3g}); use point_cells='corner_mean'",
            path=wheres[k],
        )
    return cells.T.reshape(-1, grid.ny, grid.nx)


def _iter_directory(path: Path, wanted: set[int] | None) -> Iterator[tuple[int, str, bytes]]:
    for p in sorted(path.iterdir()):
        i = _frame_index(p.name)
        if i is None or (wanted is not None and i not in wanted):
            continue
        yield i, str(p), p.read_bytes()


def _iter_tar(path: Path, wanted: set[int] | None) -> Iterator[tuple[int, str, bytes]]:
    """Members in archive order (the archives are not sorted); stops once ``wanted`` is read."""
    remaining = None if wanted is None else set(wanted)
    try:
        with tarfile.open(path, mode="r|*") as tf:
            for member in tf:
                if not member.isfile():
                    continue
                i = _frame_index(member.name)
                if i is None or (remaining is not None and i not in remaining):
                    continue
                f = tf.extractfile(member)
                if f is None:
                    continue
                yield i, f"{path}:{member.name}", f.read()
                if remaining is not None:
                    remaining.discard(i)
                    if not remaining:
                        return
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise InputError(f"cannot read archive ({exc})", path=str(path)) from None


def _list_indices(path: Path) -> list[int] | None:
    """Frame indices of a directory (cheap); None for archives (known only after reading)."""
    if path.is_dir():
        return sorted(i for p in path.iterdir() if (i := _frame_index(p.name)) is not None)
    return None


def import_frames(
    path: Path,
    *,
    size_m: tuple[float, float] = (500.0, 250.0),
    cell_m: float = 5.0,
    origin_shift: tuple[float, float] = (250.0, 125.0),
    max_frames: int | None = None,
    point_cells: PointCells = "invert",
) -> PlumeField:
    """Read ``output_<i>.csv`` frames (directory, ``.tar`` or ``.tar.xz``) onto the local grid.

    Frame ``i`` is at ``t = i`` s, the index the authors' sonde reads at whole second i (their
    exports hold i + 1 s of release: the mass of ``output_i`` is Q·(i + 1); at steady state the
    one-second shift is immaterial). ``local = csv − origin_shift``. Values are kept as exported
    (tiny negatives included; the sonde clips). ``max_frames`` reads only frames
    ``0 … max_frames−1``.
    ``point_cells`` chooses how a mesh-point layout becomes cell values (module docstring).
    """
    path = Path(path)
    if not path.exists():
        raise InputError("frames path does not exist", path=str(path))
    if max_frames is not None and max_frames < 1:
        raise InputError(f"max_frames must be >= 1, got {max_frames}", path=str(path))
    if point_cells not in ("invert", "corner_mean"):
        raise ValueError(f"unknown point_cells {point_cells!r}")
    grid = Grid.for_workspace(size_m, cell_m)
    shift = (float(origin_shift[0]), float(origin_shift[1]))

    wanted = None if max_frames is None else set(range(max_frames))
    if path.is_dir():
        if not _list_indices(path):
            raise InputError("no output_<i>.csv frames found", path=str(path))
        source: Iterator[tuple[int, str, bytes]] = _iter_directory(path, wanted)
    else:
        source = _iter_tar(path, wanted)

    frames: dict[int, np.ndarray] = {}  # cell values (ny, nx) float32
    point_frames: dict[int, tuple[np.ndarray, str]] = {}  # node values, file: inverted at the end
    layouts: set[str] = set()
    mapping: _Mapping | None = None
    for i, where, data in source:
        if i in frames or i in point_frames:
            raise InputError(f"frame {i} appears twice", path=where)
        coords, values = _parse(data, where)
        if (
            mapping is None
            or mapping.coords.shape != coords.shape
            or not np.array_equal(mapping.coords, coords)
        ):
            mapping = _build_mapping(coords, grid, shift, where)
        layouts.add(mapping.layout)
        if mapping.layout == "centres":
            cells = np.empty(grid.nx * grid.ny, dtype=np.float32)
            cells[mapping.order] = values
            frames[i] = cells.reshape(grid.shape)
        elif point_cells == "corner_mean":
            frames[i] = _corner_mean(_node_values(values, mapping, grid), grid).astype(np.float32)
        else:
            point_frames[i] = (_node_values(values, mapping, grid), where)

    have = sorted(set(frames) | set(point_frames))
    if not have:
        raise InputError("no output_<i>.csv frames found", path=str(path))
    n = len(have) if max_frames is None else max_frames
    missing = sorted(set(range(n)) - set(have))
    if missing:
        shown = ", ".join(str(k) for k in missing[:5]) + (" …" if len(missing) > 5 else "")
        raise InputError(
            f"frames must be consecutive from output_0.csv; missing frame(s) {shown} "
            f"(found {len(have)}, last output_{have[-1]}.csv)",
            path=str(path),
        )
    conc = np.empty((n, grid.ny, grid.nx), dtype=np.float32)
    for k, cells in frames.items():
        conc[k] = cells
    if point_frames:
        keys = sorted(point_frames)
        nodes = np.stack([point_frames[k][0] for k in keys], axis=1)
        conc[keys] = _invert_points(nodes, grid, [point_frames[k][1] for k in keys])
    t = np.arange(n, dtype=np.float64) * _FRAME_INTERVAL_S
    return PlumeField(
        concentration=conc,
        t=t,
        x=grid.x,
        y=grid.y,
        attrs={
            "solver": "frames",
            "frames": str(path),
            "layout": ",".join(sorted(layouts)),
            "point_cells": point_cells if "points" in layouts else None,
        },
    )
