"""Importer of ParaView/OpenFOAM CSV frames: synthetic round trips, bad input, the paper's data."""

from __future__ import annotations

import tarfile
from pathlib import Path

import numpy as np
import pytest

from sourcetrack.errors import InputError
from sourcetrack.sim.frames import cell_to_point_operator, import_frames

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
PAPER = SHARED / "reference" / "paper-openfoam"
HEADER = '"Points:0","Points:1","Points:2","T","U:0","U:1","U:2"'

# A small workspace: 6 × 4 cells of 5 m, CSV origin at the south-west corner.
SIZE = (30.0, 20.0)
CELL = 5.0
SHIFT = (15.0, 10.0)
NX, NY = 6, 4


def _field(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.0, 9.0, size=(NY, NX)).round(4)
    f[0, 1] = -0.0031  # the paper's frames hold tiny negatives
    return f


def _write(path: Path, rows: np.ndarray, header: str = HEADER) -> None:
    lines = [header] + [",".join(f"{v:.10g}" for v in r) + ",1.2247,1.2247,0" for r in rows]
    path.write_text("\n".join(lines) + "\n")


def _centre_rows(cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    iy, ix = np.divmod(np.arange(NX * NY), NX)
    rows = np.column_stack(
        [(ix + 0.5) * CELL, (iy + 0.5) * CELL, np.full(ix.size, 0.5), cells.ravel()]
    )
    return rows[rng.permutation(len(rows))]  # row order must not matter


def _point_rows(cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """ParaView-style cell-to-point values: each point the mean of the cells sharing it."""
    pad = np.pad(cells, 1)
    ones = np.pad(np.ones_like(cells), 1)
    s = pad[:-1, :-1] + pad[:-1, 1:] + pad[1:, :-1] + pad[1:, 1:]
    n = ones[:-1, :-1] + ones[:-1, 1:] + ones[1:, :-1] + ones[1:, 1:]
    nodes = s / n
    jy, jx = np.divmod(np.arange((NX + 1) * (NY + 1)), NX + 1)
    layers = [
        np.column_stack([jx * CELL, jy * CELL, np.full(jx.size, z), nodes.ravel()])
        for z in (0.0, 1.0)
    ]
    rows = np.vstack(layers)
    return rows[rng.permutation(len(rows))]


def _make_dir(tmp: Path, fields: list[np.ndarray], layout: str) -> Path:
    d = tmp / f"frames_{layout}"
    d.mkdir()
    rng = np.random.default_rng(7)
    for i, f in enumerate(fields):
        rows = _centre_rows(f, rng) if layout == "centres" else _point_rows(f, rng)
        _write(d / f"output_{i}.csv", rows)
    return d


def _load(path: Path, **kw):
    return import_frames(path, size_m=SIZE, cell_m=CELL, origin_shift=SHIFT, **kw)


# ---------------------------------------------------------------- synthetic round trips


def test_centres_round_trip_by_coordinates(tmp_path: Path) -> None:
    fields = [_field(s) for s in range(3)]
    pf = _load(_make_dir(tmp_path, fields, "centres"))
    assert pf.concentration.shape == (3, NY, NX)
    assert pf.concentration.dtype == np.float32
    np.testing.assert_array_equal(pf.concentration, np.array(fields, dtype=np.float32))
    np.testing.assert_array_equal(pf.t, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(pf.x, [-12.5, -7.5, -2.5, 2.5, 7.5, 12.5])
    np.testing.assert_allclose(pf.y, [-7.5, -2.5, 2.5, 7.5])
    assert pf.attrs["layout"] == "centres"
    assert pf.concentration.min() < 0  # negatives are kept (the sonde clips)


def test_points_inverted_back_to_cells(tmp_path: Path) -> None:
    fields = [_field(s) for s in range(2)]
    pf = _load(_make_dir(tmp_path, fields, "points"))
    assert pf.attrs["layout"] == "points"
    np.testing.assert_allclose(pf.concentration, np.array(fields), atol=1e-6)


def test_points_corner_mean_option(tmp_path: Path) -> None:
    fields = [_field(3)]
    pf = _load(_make_dir(tmp_path, fields, "points"), point_cells="corner_mean")
    nodes = (cell_to_point_operator(NX, NY) @ fields[0].ravel()).reshape(NY + 1, NX + 1)
    expect = 0.25 * (nodes[:-1, :-1] + nodes[:-1, 1:] + nodes[1:, :-1] + nodes[1:, 1:])
    np.testing.assert_allclose(pf.concentration[0], expect, atol=1e-6)


def test_cell_to_point_operator_weights() -> None:
    m = cell_to_point_operator(NX, NY).toarray()
    np.testing.assert_allclose(m.sum(axis=1), 1.0)
    nnz = (m > 0).sum(axis=1).reshape(NY + 1, NX + 1)
    assert nnz[0, 0] == nnz[-1, -1] == 1 and nnz[0, 3] == nnz[2, 0] == 2 and nnz[2, 3] == 4


@pytest.mark.parametrize("mode", ["w", "w:xz"])
def test_tar_equals_directory(tmp_path: Path, mode: str) -> None:
    fields = [_field(s) for s in range(4)]
    d = _make_dir(tmp_path, fields, "centres")
    tar = tmp_path / ("f.tar" if mode == "w" else "f.tar.xz")
    with tarfile.open(tar, mode) as tf:
        for i in (2, 0, 3, 1):  # archive order is not numeric order
            tf.add(d / f"output_{i}.csv", arcname=f"dispersion/output_{i}.csv")
    a = _load(d)
    b = _load(tar)
    np.testing.assert_array_equal(a.concentration, b.concentration)
    c = _load(tar, max_frames=2)
    np.testing.assert_array_equal(c.concentration, a.concentration[:2])


# ---------------------------------------------------------------- bad input


def _expect_error(path: Path, fragment: str, name: str, **kw) -> None:
    with pytest.raises(InputError) as exc:
        _load(path, **kw)
    msg = str(exc.value)
    assert name in msg, msg
    assert fragment in msg, msg
    assert "\n" not in msg


def test_missing_path(tmp_path: Path) -> None:
    _expect_error(tmp_path / "nope", "does not exist", "nope")


def test_missing_frame(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)] * 3, "centres")
    (d / "output_1.csv").unlink()
    _expect_error(d, "missing frame(s) 1", str(d))


def test_frame_zero_missing(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)] * 2, "centres")
    (d / "output_0.csv").unlink()
    _expect_error(d, "missing frame(s) 0", str(d))


def test_empty_directory(tmp_path: Path) -> None:
    _expect_error(tmp_path, "no output_", str(tmp_path))


def test_wrong_columns(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)] * 2, "centres")
    text = (d / "output_1.csv").read_text().replace('"T"', '"C"')
    (d / "output_1.csv").write_text(text)
    _expect_error(d, "missing column(s) T", "output_1.csv")


def test_wrong_row_count(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)] * 2, "centres")
    lines = (d / "output_1.csv").read_text().splitlines()
    (d / "output_1.csv").write_text("\n".join(lines[:-1]) + "\n")
    _expect_error(d, "has 23 rows, expected 24", "output_1.csv")


def test_wrong_point_count(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "points")
    lines = (d / "output_0.csv").read_text().splitlines()
    (d / "output_0.csv").write_text("\n".join(lines[:-1]) + "\n")
    _expect_error(d, "mesh-point frame has 69 rows", "output_0.csv")


def test_non_numeric(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "centres")
    lines = (d / "output_0.csv").read_text().splitlines()
    parts = lines[5].split(",")
    parts[3] = "abc"
    lines[5] = ",".join(parts)
    (d / "output_0.csv").write_text("\n".join(lines) + "\n")
    _expect_error(d, "not a numeric CSV frame", "output_0.csv")


def test_empty_value(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "centres")
    lines = (d / "output_0.csv").read_text().splitlines()
    parts = lines[4].split(",")
    parts[3] = ""
    lines[4] = ",".join(parts)
    (d / "output_0.csv").write_text("\n".join(lines) + "\n")
    _expect_error(d, "line 5", "output_0.csv")


def test_duplicate_cell(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "centres")
    lines = (d / "output_0.csv").read_text().splitlines()
    a, b = lines[1].split(","), lines[2].split(",")
    b[:3] = a[:3]  # row 2 now claims row 1's cell; one cell is left empty
    lines[2] = ",".join(b)
    (d / "output_0.csv").write_text("\n".join(lines) + "\n")
    _expect_error(d, "exactly once", "output_0.csv")


def test_off_grid_coordinates(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "centres")
    lines = (d / "output_0.csv").read_text().splitlines()
    parts = lines[3].split(",")
    parts[0] = str(float(parts[0]) + 1.0)
    lines[3] = ",".join(parts)
    (d / "output_0.csv").write_text("\n".join(lines) + "\n")
    _expect_error(d, "neither all cell centres nor all mesh points", "output_0.csv")


def test_points_that_are_not_a_cell_average(tmp_path: Path) -> None:
    d = _make_dir(tmp_path, [_field(0)], "points")
    rng = np.random.default_rng(1)
    jy, jx = np.divmod(np.arange((NX + 1) * (NY + 1)), NX + 1)
    nodes = rng.uniform(0, 5, jx.size)  # independent values: no cell field averages to them
    rows = np.vstack(
        [np.column_stack([jx * CELL, jy * CELL, np.full(jx.size, z), nodes]) for z in (0, 1)]
    )
    _write(d / "output_0.csv", rows)
    _expect_error(d, "not a cell-to-point average", "output_0.csv")
    pf = _load(d, point_cells="corner_mean")  # the plain corner mean accepts any point set
    n2 = nodes.reshape(NY + 1, NX + 1)
    expect = 0.25 * (n2[:-1, :-1] + n2[:-1, 1:] + n2[1:, :-1] + n2[1:, 1:])
    np.testing.assert_allclose(pf.concentration[0], expect, atol=1e-5)


# ---------------------------------------------------------------- the paper's frames

needs_paper = pytest.mark.skipif(not PAPER.is_dir(), reason="paper frames (../shared) absent")


def _member_as_frame0(archive: Path, index: int, tmp: Path) -> Path:
    """Copy one member of a paper archive into a fresh directory as output_0.csv."""
    want = f"dispersion/output_{index}.csv"
    d = tmp / f"{archive.stem}_{index}"
    d.mkdir()
    with tarfile.open(archive, "r|xz") as tf:
        for m in tf:
            if m.name == want:
                f = tf.extractfile(m)
                assert f is not None
                (d / "output_0.csv").write_bytes(f.read())
                return d
    raise AssertionError(f"{want} not in {archive}")


@pytest.fixture(scope="module")
def late_frames(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    tmp = tmp_path_factory.mktemp("paper")
    out = {}
    for s in ("a", "b", "c"):
        pf = import_frames(_member_as_frame0(PAPER / f"{s}.tar.xz", 300, tmp))
        out[s] = pf.concentration[0]
        out[s + "_layout"] = pf.attrs["layout"]
    return out


@needs_paper
def test_paper_archive_first_frames() -> None:
    pf = import_frames(PAPER / "a.tar.xz", max_frames=3)
    assert pf.concentration.shape == (3, 50, 100)
    np.testing.assert_allclose(pf.x[[0, -1]], [-247.5, 247.5])
    np.testing.assert_allclose(pf.y[[0, -1]], [-122.5, 122.5])
    np.testing.assert_array_equal(pf.t, [0.0, 1.0, 2.0])
    assert pf.attrs["layout"] == "centres"
    # The exported mass grows by 100 per frame from the first one on (5 m × 5 m × 1 m cells).
    mass = pf.concentration.sum(axis=(1, 2)) * 25.0
    np.testing.assert_allclose(mass, [100.0, 200.0, 300.0], rtol=1e-3)


def _peak(frame: np.ndarray) -> tuple[float, float]:
    iy, ix = np.unravel_index(np.argmax(frame), frame.shape)
    return -247.5 + 5.0 * ix, -122.5 + 5.0 * iy


@needs_paper
def test_paper_late_frame_peaks(late_frames: dict) -> None:
    assert late_frames["a_layout"] == late_frames["b_layout"] == "centres"
    assert late_frames["c_layout"] == "points"
    assert _peak(late_frames["a"]) == (2.5, 2.5)
    assert _peak(late_frames["b"]) == (102.5, -52.5)
    px, py = _peak(late_frames["c"])
    assert np.hypot(px + 100.0, py + 50.0) < 5.0
    assert int((late_frames["a"] >= 0.1).sum()) == 272  # docs/method.md §2
    assert 8.0 < late_frames["a"].max() < 8.3


@needs_paper
def test_paper_points_layout_recovers_cell_field(late_frames: dict) -> None:
    """c and a share the flow; c's source is 21 × 11 cells south-west of a's. Near the source
    (before either plume meets a boundary) c's recovered cells must equal a's shifted cells."""
    a, c = late_frames["a"], late_frames["c"]
    shifted = a[11:, 21:]  # a's field seen from c's source
    win = (slice(5, 25), slice(15, 45))
    np.testing.assert_allclose(c[:39, :79][win], shifted[win], atol=2e-3)


@needs_paper
def test_paper_points_layout_mirrors_scenario_b(late_frames: dict) -> None:
    """b (cell centres) is c (mesh points) mirrored in x: source (±102.5, −52.5), flow (∓u, u).
    The whole recovered c frame, boundaries included, must equal b's mirrored cells."""
    np.testing.assert_allclose(late_frames["c"][:, ::-1], late_frames["b"], atol=3e-3)
