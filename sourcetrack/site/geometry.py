"""Polygons in local metres: the closing rule, point-in-land tests and rasterisation.

Plain numpy, no optional dependency: inline land needs nothing beyond the core. A polygon is a
list of rings (the first the outline, the others holes), each ring an (n, 2) array whose last
vertex repeats the first. Inside is decided by the even-odd rule over all rings of one polygon
(so holes are water), and land is the union of the polygons.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Most vertices of one inline ring (the self-intersection check is quadratic in them); a
#: larger coast belongs in a GeoJSON file.
MAX_INLINE_VERTICES = 2000
#: Most vertices of all land together (rasterisation costs rows × edges).
MAX_LAND_VERTICES = 200_000

Ring = np.ndarray  # (n, 2) float, closed: ring[0] == ring[-1]
Polygon = list[Ring]  # outline, then holes


def check_polygon(vertices: Sequence[Sequence[float]]) -> str | None:
    """Why ``vertices`` is not a closed simple ring, or None when it is.

    The rule: the last vertex equals the first (the ring is written closed, as in GeoJSON),
    there are at least 3 distinct vertices, the area is not zero, and no two edges cross or
    touch except neighbours at their shared vertex.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        return "must be a list of [x, y] vertices"
    if len(v) > MAX_INLINE_VERTICES + 1:
        return (f"has {len(v)} vertices (at most {MAX_INLINE_VERTICES} inline; give a larger "
                "coast as a GeoJSON file)")
    if len(v) < 4 or not np.array_equal(v[0], v[-1]):
        return ("does not close: the last vertex must equal the first, around at least 3 "
                f"distinct vertices (got {len(v)} vertices, first {v[0].tolist()}, last "
                f"{v[-1].tolist()})")
    return ring_problem(v)


def ring_problem(ring: np.ndarray) -> str | None:
    """Why a closed ring is degenerate or self-intersecting, or None."""
    pts = ring[:-1]
    if len({(float(x), float(y)) for x, y in pts}) < 3:
        return "does not close: it needs at least 3 distinct vertices"
    edges = np.stack([ring[:-1], ring[1:]], axis=1)  # (n, 2, 2)
    n = len(edges)
    keep = np.any(edges[:, 0] != edges[:, 1], axis=1)  # repeated vertices are not edges
    idx = np.flatnonzero(keep)
    if len(idx) > 3:
        i, j = np.triu_indices(len(idx), k=1)
        a, b = idx[i], idx[j]
        neighbours = (b - a == 1) | ((a == idx[0]) & (b == idx[-1]))
        a, b = a[~neighbours], b[~neighbours]
        hit = _segments_meet(edges[a], edges[b])
        if np.any(hit):
            k = int(np.argmax(hit))
            return (f"is self-intersecting (edges {int(a[k])} and {int(b[k])} of {n} cross or "
                    "touch)")
    if abs(ring_area(ring)) <= 0.0:
        return "has zero area"
    return None


def _segments_meet(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Do segments p[k] and q[k] (each (m, 2, 2)) intersect or touch?"""

    def orient(a, b, c):
        return np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                       - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    def on_segment(a, b, c):  # c collinear with ab: within its box?
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return np.all((lo <= c) & (c <= hi), axis=1)

    p1, p2, q1, q2 = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    o1, o2 = orient(p1, p2, q1), orient(p1, p2, q2)
    o3, o4 = orient(q1, q2, p1), orient(q1, q2, p2)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (((o1 == 0) & on_segment(p1, p2, q1)) | ((o2 == 0) & on_segment(p1, p2, q2))
             | ((o3 == 0) & on_segment(q1, q2, p1)) | ((o4 == 0) & on_segment(q1, q2, p2)))
    return proper | touch


def ring_area(ring: np.ndarray) -> float:
    """Signed area (m², > 0 anticlockwise) of a closed ring (shoelace)."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _edges(polygon: Polygon) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All edges of a polygon's rings as (x1, y1, x2, y2) arrays."""
    segs = np.concatenate([np.stack([r[:-1], r[1:]], axis=1) for r in polygon])
    return segs[:, 0, 0], segs[:, 0, 1], segs[:, 1, 0], segs[:, 1, 1]


def points_in_land(polygons: Sequence[Polygon], x_m: np.ndarray, y_m: np.ndarray
                   ) -> np.ndarray:
    """Boolean array: is each point (x_m[k], y_m[k]) inside any polygon (even-odd per polygon)?

    A point exactly on an edge counts by the half-open crossing rule (consistent between
    neighbouring cells, so a grid is never counted twice or missed)."""
    x = np.asarray(x_m, dtype=float).ravel()
    y = np.asarray(y_m, dtype=float).ravel()
    inside = np.zeros(x.shape, dtype=bool)
    for polygon in polygons:
        x1, y1, x2, y2 = _edges(polygon)
        odd = np.zeros(x.shape, dtype=bool)
        for k in range(len(x1)):  # per edge, vectorised over the points
            crosses = (y1[k] > y) != (y2[k] > y)
            if not np.any(crosses):
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                xc = x1[k] + (y - y1[k]) * (x2[k] - x1[k]) / (y2[k] - y1[k])
            odd ^= crosses & (x < xc)
        inside |= odd
    return inside.reshape(np.shape(x_m))


def rasterise(polygons: Sequence[Polygon], x_centres: np.ndarray, y_centres: np.ndarray
              ) -> np.ndarray:
    """Land mask ``[iy, ix]`` of a regular grid: True where the cell centre is in land.

    A scanline fill, costing rows × edges + cells (not cells × edges): for each row the
    crossings of the horizontal line through its centres are sorted, and the centres between
    odd and even crossings are inside (the same half-open rule as ``points_in_land``).
    """
    xc = np.asarray(x_centres, dtype=float)
    yc = np.asarray(y_centres, dtype=float)
    mask = np.zeros((len(yc), len(xc)), dtype=bool)
    for polygon in polygons:
        x1, y1, x2, y2 = _edges(polygon)
        lo, hi = np.minimum(y1, y2), np.maximum(y1, y2)
        rows = np.flatnonzero((yc >= lo.min()) & (yc < hi.max()))
        for iy in rows:
            y = yc[iy]
            crosses = (y1 > y) != (y2 > y)
            if not np.any(crosses):
                continue
            a1, b1, a2, b2 = x1[crosses], y1[crosses], x2[crosses], y2[crosses]
            xs = np.sort(a1 + (y - b1) * (a2 - a1) / (b2 - b1))
            # centres x < crossing count the crossings to their right: inside when odd
            count_right = len(xs) - np.searchsorted(xs, xc, side="right")
            mask[iy] |= (count_right % 2) == 1
    return mask
