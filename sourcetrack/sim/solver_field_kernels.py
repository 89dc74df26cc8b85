"""Compiled kernels of the "alternating" plume scheme in a current that varies from face to face
(a site's current, ``sourcetrack.site``) and with land faces closed.

The same scheme as ``solver_kernels`` (read it first): dimension split with alternating order,
each sweep flux-limited Lax–Wendroff advection (Sweby form) then ``nd`` centred diffusion
passes, the source half before and half after each step, frames the fac × fac block means.
What differs:

- every face has its own Courant number C_f = u_f h / dx (``cx [ny, nx+1]``, ``cy [ny+1, nx]``),
  zero on faces closed by land; diffusion is multiplied by the open-face mask, so no tracer
  crosses a land face by either process and land cells stay at 0;
- ghost cells are chosen per line from the sign of its own edge faces;
- positivity. With 0 ≤ φ ≤ min(2r, 2) and |C_f| ≤ 1 each face's flux lies between C²·c_up and
  C(2 − C)·c_up, i.e. it has the sign of the flow and at most the upwind cell's content. A cell
  loses mass through its outgoing faces only, so it stays ≥ 0 while their sum is ≤ its content:
  always true where the flow does not diverge along the sweep line (one outgoing face), as in
  a uniform flow (then this kernel computes what ``solver_kernels`` does, to round-off). Where
  both faces of a cell are outgoing (a divergent cell, e.g. a stagnation point on a coast)
  the two fluxes are scaled down together to the cell's content. Scaling a face's flux changes
  its one receiving neighbour's inflow only, so the update stays conservative.

Mass: every face flux is subtracted from one cell and added to the other, so the tracer mass is
conserved exactly (to round-off) whatever the divergence of the velocity field; only the outer
faces change it, and their flux is accumulated as outflow.

Self-contained (numba's cache notices edits only to a compiled function's own file).
"""

from __future__ import annotations

from numba import njit

NG = 2
_LIM_VAN_LEER = 0
_LIM_MC = 1
_LIM_SUPERBEE = 2


@njit(cache=True, error_model="numpy", inline="always")
def _slope(a: float, b: float, lim: int) -> float:
    """φ(r)·b for r = a/b (as ``solver_kernels._slope``)."""
    if lim == _LIM_VAN_LEER:
        return (a * abs(b) + abs(a) * b) / (abs(a) + abs(b) + 1e-300)
    if a * b <= 0.0:
        return 0.0
    aa = abs(a)
    bb = abs(b)
    if lim == _LIM_MC:
        m = min(2.0 * aa, 0.5 * (aa + bb), 2.0 * bb)
    else:
        m = max(min(2.0 * aa, bb), min(aa, 2.0 * bb))
    return m if b > 0.0 else -m


@njit(cache=True, error_model="numpy", inline="always")
def _flux(cf, cll, cl, cr, crr, lim, corr):
    """Advective flux (× h/dx) through a face of Courant number ``cf`` between cells l and r."""
    if cf > 0.0:
        hc = 0.5 * abs(cf) * (1.0 - abs(cf)) * corr
        return cf * cl + hc * _slope(cl - cll, cr - cl, lim)
    if cf < 0.0:
        hc = 0.5 * abs(cf) * (1.0 - abs(cf)) * corr
        return cf * cr + hc * _slope(crr - cr, cr - cl, lim)
    return 0.0


@njit(cache=True, error_model="numpy")
def _limit_divergent(g, cells):  # pragma: no cover - compiled
    """Scale the two outgoing fluxes of a cell whose faces both point out to its content."""
    for i in range(cells.shape[0]):
        out_w = -g[i] if g[i] < 0.0 else 0.0
        out_e = g[i + 1] if g[i + 1] > 0.0 else 0.0
        if out_w > 0.0 and out_e > 0.0:
            total = out_w + out_e
            if total > cells[i]:
                s = cells[i] / total
                g[i] *= s
                g[i + 1] *= s


@njit(cache=True, error_model="numpy")
def _apply(row, g, tiny):  # pragma: no cover - compiled
    for i in range(row.shape[0]):
        v = row[i] - (g[i + 1] - g[i])
        row[i] = v if v > tiny else 0.0


@njit(cache=True, error_model="numpy")
def sweep_x(c, g, cx, ox, dnum, nd, lim, corr, diff_first, tiny):  # pragma: no cover
    """x advection with per-face Courant numbers ``cx`` then ``nd`` masked diffusion passes
    (reversed if ``diff_first``), row by row; returns the outflow."""
    ny = c.shape[0] - 2 * NG
    nx = c.shape[1] - 2 * NG
    lo = NG
    hi = NG + nx - 1
    out = 0.0
    for j in range(ny):
        row = c[NG + j]
        cw = cx[j, 0]
        ce = cx[j, nx]
        for p in range(2):
            # ghosts: c = 0 beyond an inflow face, a copy of the edge cell otherwise
            if cw > 0.0:
                row[lo - 1] = 0.0
                row[lo - 2] = 0.0
            else:
                row[lo - 1] = row[lo]
                row[lo - 2] = row[lo]
            if ce < 0.0:
                row[hi + 1] = 0.0
                row[hi + 2] = 0.0
            else:
                row[hi + 1] = row[hi]
                row[hi + 2] = row[hi]
            if (p == 0) != diff_first:
                for f in range(nx + 1):  # face f between cells f-1 and f (row index lo+f)
                    k = lo + f
                    g[f] = _flux(cx[j, f], row[k - 2], row[k - 1], row[k], row[k + 1], lim,
                                 corr)
                _limit_divergent(g, row[lo : lo + nx])
                _apply(row[lo : lo + nx], g, tiny)
                out += g[nx] - g[0]
            else:
                for _ in range(nd):
                    for f in range(nx + 1):
                        k = lo + f
                        g[f] = dnum * (row[k - 1] - row[k]) * ox[j, f]
                    _apply(row[lo : lo + nx], g, tiny)
                    out += g[nx] - g[0]
                    if cw > 0.0:  # the ghosts follow the edge cell between passes
                        row[lo - 1] = 0.0
                    else:
                        row[lo - 1] = row[lo]
                    if ce < 0.0:
                        row[hi + 1] = 0.0
                    else:
                        row[hi + 1] = row[hi]
    return out


@njit(cache=True, error_model="numpy")
def _ghost_rows(c, cy):  # pragma: no cover - compiled
    ny = c.shape[0] - 2 * NG
    nx = c.shape[1] - 2 * NG
    lo = NG
    hi = NG + ny - 1
    for i in range(nx):
        ci = NG + i
        if cy[0, i] > 0.0:
            c[lo - 1, ci] = 0.0
            c[lo - 2, ci] = 0.0
        else:
            c[lo - 1, ci] = c[lo, ci]
            c[lo - 2, ci] = c[lo, ci]
        if cy[ny, i] < 0.0:
            c[hi + 1, ci] = 0.0
            c[hi + 2, ci] = 0.0
        else:
            c[hi + 1, ci] = c[hi, ci]
            c[hi + 2, ci] = c[hi, ci]


@njit(cache=True, error_model="numpy")
def _pass_y(c, gy, advect, cy, oy, lim, corr, dnum, tiny):  # pragma: no cover
    """One y pass over the whole field: all face fluxes from the old values, then the update."""
    ny = c.shape[0] - 2 * NG
    nx = c.shape[1] - 2 * NG
    lo = NG
    c0 = NG
    _ghost_rows(c, cy)
    for k in range(ny + 1):  # face k between rows k-1 and k
        r = lo + k
        gk = gy[k]
        if advect:
            for i in range(nx):
                ci = c0 + i
                gk[i] = _flux(cy[k, i], c[r - 2, ci], c[r - 1, ci], c[r, ci], c[r + 1, ci], lim,
                              corr)
        else:
            for i in range(nx):
                ci = c0 + i
                gk[i] = dnum * (c[r - 1, ci] - c[r, ci]) * oy[k, i]
    if advect:  # divergent cells (both y faces outgoing), row by row
        for j in range(ny):
            below = gy[j]
            above = gy[j + 1]
            row = c[lo + j, c0 : c0 + nx]
            for i in range(nx):
                if below[i] < 0.0 and above[i] > 0.0:
                    total = above[i] - below[i]
                    if total > row[i]:
                        s = row[i] / total
                        below[i] *= s
                        above[i] *= s
    out = 0.0
    for i in range(nx):
        out += gy[ny, i] - gy[0, i]
    for j in range(ny):
        row = c[lo + j, c0 : c0 + nx]
        below = gy[j]
        above = gy[j + 1]
        for i in range(nx):
            v = row[i] - (above[i] - below[i])
            row[i] = v if v > tiny else 0.0
    return out


@njit(cache=True, error_model="numpy")
def sweep_y(c, gy, cy, oy, dnum, nd, lim, corr, diff_first, tiny):  # pragma: no cover
    out = 0.0
    for p in range(2):
        if (p == 0) != diff_first:
            out += _pass_y(c, gy, True, cy, oy, lim, corr, 0.0, tiny)
        else:
            for _ in range(nd):
                out += _pass_y(c, gy, False, cy, oy, lim, corr, dnum, tiny)
    return out


@njit(cache=True, error_model="numpy")
def march_interval(c, frame, n, h, nd, cxs, cys, which, ox, oy, dnum, lim, corr, src_iy,
                   src_ix, src_w, src_conc_rate, tiny, fac, gx, gy, rowbuf, step
                   ):  # pragma: no cover - compiled
    """March one output interval of ``n`` substeps of ``h`` seconds; substep k moves with the
    Courant numbers ``cxs[which[k]]``, ``cys[which[k]]``. Fills ``frame`` with the fac × fac
    block means; returns (step, outflow in the interval, total of the internal cells)."""
    outflow = 0.0
    for k in range(n):
        cx = cxs[which[k]]
        cy = cys[which[k]]
        for s in range(src_w.shape[0]):
            c[src_iy[s], src_ix[s]] += src_w[s] * src_conc_rate * 0.5 * h
        if step % 2 == 0:
            outflow += sweep_x(c, gx, cx, ox, dnum, nd, lim, corr, False, tiny)
            outflow += sweep_y(c, gy, cy, oy, dnum, nd, lim, corr, False, tiny)
        else:
            outflow += sweep_y(c, gy, cy, oy, dnum, nd, lim, corr, True, tiny)
            outflow += sweep_x(c, gx, cx, ox, dnum, nd, lim, corr, True, tiny)
        for s in range(src_w.shape[0]):
            c[src_iy[s], src_ix[s]] += src_w[s] * src_conc_rate * 0.5 * h
        step += 1
    nyc = frame.shape[0]
    nxc = frame.shape[1]
    inv = 1.0 / (fac * fac)
    total = 0.0
    for jc in range(nyc):
        for i in range(nxc):
            rowbuf[i] = 0.0
        for a in range(fac):
            crow = c[NG + jc * fac + a]
            for i in range(nxc):
                base = NG + i * fac
                acc = 0.0
                for b in range(fac):
                    acc += crow[base + b]
                rowbuf[i] += acc
        for i in range(nxc):
            frame[jc, i] = rowbuf[i] * inv
            total += rowbuf[i]
    return step, outflow, total
