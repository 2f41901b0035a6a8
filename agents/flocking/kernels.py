"""Compiled inner loops of the flocking step (numba).

An agent with no obstacle in view spends its step on small-polygon arithmetic: the
half-planes of its Voronoi cell and mirrors, Sutherland–Hodgman clipping of the sensing
disc, the centroid quadrature with the navigation function at every node, and the
projection of the centroid onto ``W_δ ∩ {||x - q|| < u_max}``. Written with numpy these
were some 500 Python-level calls per step, so the interpreter, not the arithmetic, was
the cost, and it grows three- to fourfold when a hundred robot processes share two cores
and every step starts with cold caches. Here the same algorithms run as compiled loops.
With obstacles in view the region itself stays a shapely computation (line of sight),
but its centroid quadrature and every navigation-function lookup are compiled too.

Each kernel is the compiled twin of a reference in plain numpy/Python, which stays the
specification (``FlockingParams(compiled=False)`` runs it):

- :func:`open_cells`: :func:`commflock.agents.geometry.voronoi.mirror_if_outside`,
  :func:`commflock.agents.geometry.voronoi.bisector_halfplanes` and ``commflock.agents.flocking.step.polygons._disc_cells``;
- :func:`triangles_centroid` and :func:`fan_centroid` (its convex case): ``quadrature_nodes``
  (after ``fan_triangles``) + ``NavigationFunction`` evaluation + the weighted mean of
  :func:`commflock.agents.flocking.step.centroid.region_centroid`;
- :func:`disc_projection`: ``_PolygonDiscSet.empty`` and ``.project``; :func:`disc_search`:
  ``commflock.agents.flocking.step.search._search`` over that set;
- :func:`nf_value` and :func:`nf_points`: the navigation function at one point and at an
  (M, 2) array; ``NavigationFunction`` evaluates with them, its ``numpy_values`` is the
  reference;
- :func:`nf_grid`: the breadth-first solve of ``NavigationFunction.build`` (which uses
  scipy's Dijkstra on unit edges) and the usable mask and corner table of its constructor,
  for :mod:`commflock.agents.geometry.navigation_added` (equal to the bit: hop counts are
  integers);
- :func:`open_step`: the whole step with no obstacle in view, the kernels above called in
  the order :func:`commflock.agents.flocking.step.waypoint.flocking_step` calls them with Python in between (the
  same results to the bit).

They follow the references operation by operation, so they agree to round-off (sums of
many terms are taken in a fixed order, where numpy may use BLAS); ``tests/
test_flocking_kernels.py`` compares both on random configurations. Compiled code is
cached on disk (numba's ``cache=True``) beside this file, and a wheel's build compiles it
there (``setup.py``), so an install on the machine that built it starts warm. Where the
cache is cold, two processes forked by the fork server compile it the first time, and the
server loads it from the cache before it forks any agent (:func:`warm_up`, called on import).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import threading
from typing import Callable

import numpy as np
from numba import njit

__all__ = ["open_cells", "fan_centroid", "triangles_centroid", "disc_projection", "disc_search", "nf_value",
           "nf_points", "nf_grid", "open_step", "warm_up"]

_SNAP = 1e-9  # grid units: as commflock.agents.geometry.navigation._SNAP
_INSIDE_TOL = 1e-10  # metres: as commflock.agents.flocking.step.polygons._INSIDE_TOL
_TOUCH_TOL = 1e-9  # metres: as commflock.agents.flocking.step.polygons._TOUCH_TOL
_FEW_HALFPLANES = 8  # as commflock.agents.flocking.step.polygons._FEW_HALFPLANES

OK, COINCIDENT = 0, 1  # open_cells status
CENTROID_OK, CENTROID_NO_FINITE, CENTROID_NO_NODES, CENTROID_NO_AREA = 0, 1, 2, 3  # fan_centroid status


# ------------------------------------------------------------------ clipping
@njit(cache=True)
def _clip_ordered(px, py, hx, hy, hc, order):
    """Sutherland–Hodgman in the given half-plane order (``commflock.agents.geometry.voronoi.clip_points``).

    ``px, py``: polygon (counter-clockwise, unclosed); ``hx, hy, hc``: half-planes
    ``hx x + hy y <= hc``; ``order``: indices to apply. Returns new vertex arrays, empty
    when fewer than three vertices remain.
    """
    if px.shape[0] < 3:
        return np.empty(0), np.empty(0)
    for k in order:
        nx, ny, ck = hx[k], hy[k], hc[k]
        n = px.shape[0]
        dist = np.empty(n)
        worst = -np.inf
        for i in range(n):
            dist[i] = nx * px[i] + ny * py[i] - ck
            if dist[i] > worst:
                worst = dist[i]
        if worst <= 0.0:
            continue
        ox = np.empty(2 * n)
        oy = np.empty(2 * n)
        m = 0
        qx, qy, pd = px[n - 1], py[n - 1], dist[n - 1]
        for i in range(n):
            x, y, dd = px[i], py[i], dist[i]
            if (pd > 0.0 and dd < 0.0) or (pd < 0.0 and dd > 0.0):
                t = pd / (pd - dd)
                ox[m] = qx + t * (x - qx)
                oy[m] = qy + t * (y - qy)
                m += 1
            if dd <= 0.0:
                ox[m] = x
                oy[m] = y
                m += 1
            qx, qy, pd = x, y, dd
        if m < 3:
            return np.empty(0), np.empty(0)
        px, py = ox[:m].copy(), oy[:m].copy()
    return px, py


@njit(cache=True)
def _clip_convex(px, py, hx, hy, hc):
    """``commflock.agents.geometry.voronoi.clip_convex``: only the cutting half-planes, deepest first."""
    n, h = px.shape[0], hx.shape[0]
    if n < 3:
        return np.empty(0), np.empty(0)
    if h == 0:
        return px.copy(), py.copy()
    excess = np.empty(h)
    for k in range(h):
        e = -np.inf
        for i in range(n):
            d = px[i] * hx[k] + py[i] * hy[k] - hc[k]
            if d > e:
                e = d
        excess[k] = e
    order = _deepest_first(excess)
    if order.shape[0] == 0:
        return px.copy(), py.copy()
    return _clip_ordered(px, py, hx, hy, hc, order)


@njit(cache=True)
def _deepest_first(excess):
    """Indices of the positive entries of ``excess``, largest first, equal ones in index order.

    ``np.argsort(-excess[cut], kind="mergesort")`` over ``cut = np.flatnonzero(excess > 0)``
    (a stable sort), by insertion: a cell has a few dozen half-planes, and numba's generic
    sorts cost seconds of compilation.
    """
    order = np.empty(excess.shape[0], np.int64)
    m = 0
    for k in range(excess.shape[0]):
        e = excess[k]
        if not e > 0.0:
            continue
        i = m
        while i > 0 and excess[order[i - 1]] < e:  # strictly: an equal one stays ahead
            order[i] = order[i - 1]
            i -= 1
        order[i] = k
        m += 1
    return order[:m]


@njit(cache=True)
def _square(qx, qy, r):
    return (np.array([qx - r, qx + r, qx + r, qx - r]), np.array([qy - r, qy - r, qy + r, qy + r]))


@njit(cache=True)
def _disc_polygon(qx, qy, r, unit):
    """Vertices ``q + r * unit`` of the polygonal disc, as x and y arrays (metres)."""
    n = unit.shape[0]
    px, py = np.empty(n), np.empty(n)
    for i in range(n):
        px[i] = qx + r * unit[i, 0]
        py[i] = qy + r * unit[i, 1]
    return px, py


@njit(cache=True)
def _ring(px, py):
    """The (K, 2) array of the vertices ``px, py``."""
    out = np.empty((px.shape[0], 2))
    for i in range(px.shape[0]):
        out[i, 0] = px[i]
        out[i, 1] = py[i]
    return out


@njit(cache=True)
def _columns(poly):
    """The x and y columns of a (K, 2) polygon as contiguous arrays."""
    n = poly.shape[0]
    px, py = np.empty(n), np.empty(n)
    for i in range(n):
        px[i] = poly[i, 0]
        py[i] = poly[i, 1]
    return px, py


@njit(cache=True)
def _inside_disc(px, py, qx, qy, inscribed):
    """All vertices within ``inscribed`` (the polygonal disc's inscribed radius) of q."""
    worst = 0.0
    for i in range(px.shape[0]):
        dx, dy = px[i] - qx, py[i] - qy
        d2 = dx * dx + dy * dy
        if d2 > worst:
            worst = d2
    return worst <= inscribed * inscribed


@njit(cache=True)
def _edge_halfplanes(px, py):
    """Half-planes of a convex polygon's edges of non-zero length, unit normals."""
    n = px.shape[0]
    hx, hy, hc = np.empty(n), np.empty(n), np.empty(n)
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        tx, ty = px[j] - px[i], py[j] - py[i]
        length = math.hypot(tx, ty)
        if length > 0.0:
            nx, ny = ty / length, -tx / length
            hx[m], hy[m], hc[m] = nx, ny, nx * px[i] + ny * py[i]
            m += 1
    return hx[:m], hy[:m], hc[:m]


@njit(cache=True)
def _square_cell(qx, qy, r, unit, cos_half, hx, hy, hc):
    """``commflock.agents.flocking.step.polygons._square_cell``: the disc polygon of radius r cut, via its square."""
    if r <= 0.0:
        return np.empty(0), np.empty(0)
    sx, sy = _square(qx, qy, r)
    if hx.shape[0] > _FEW_HALFPLANES:
        px, py = _clip_convex(sx, sy, hx, hy, hc)
    else:
        every = np.empty(hx.shape[0], np.int64)
        for k in range(hx.shape[0]):
            every[k] = k
        px, py = _clip_ordered(sx, sy, hx, hy, hc, every)
    if px.shape[0] < 3:
        return np.empty(0), np.empty(0)
    if _inside_disc(px, py, qx, qy, r * cos_half):
        return px, py
    dx, dy = _disc_polygon(qx, qy, r, unit)
    return _clip_convex(dx, dy, hx, hy, hc)


@njit(cache=True)
def _in_convex_hull(qx, qy, nbrs):
    """``commflock.agents.geometry.voronoi.in_convex_hull``: no angular gap of π or more."""
    ang = np.empty(nbrs.shape[0])
    m = 0
    for j in range(nbrs.shape[0]):
        x, y = nbrs[j, 0], nbrs[j, 1]
        if x != qx or y != qy:
            ang[m] = math.atan2(y - qy, x - qx)
            m += 1
    if m < 3:
        return False
    a = ang[:m]
    for i in range(1, m):  # insertion sort, NaN last as np.sort (m is a few neighbours)
        v = a[i]
        k = i
        while k > 0 and (v < a[k - 1] or (a[k - 1] != a[k - 1] and v == v)):
            a[k] = a[k - 1]
            k -= 1
        a[k] = v
    gap = a[0] + 2.0 * math.pi - a[m - 1]
    for k in range(m - 1):
        if a[k + 1] - a[k] > gap:
            gap = a[k + 1] - a[k]
    return gap < math.pi - 1e-12


@njit(cache=True)
def open_cells(q, nbrs, shares, d, bounds, radius, delta, unit, cos_half):
    """The polygons of W and W_δ of an agent with no obstacle in view.

    Parameters
    ----------
    q : (2,) float64 ndarray
        Position, metres.
    nbrs : (M, 2) float64 ndarray
        Sensed neighbours, metres.
    shares : (M,) float64 ndarray
        Boundary share of the distance to each neighbour (0.5: the bisector).
    d : float
        Mirror distance, metres.
    bounds : (4,) float64 ndarray
        World rectangle ``(xmin, ymin, xmax, ymax)``, metres.
    radius : float
        Sensing-disc radius ``R_max / 2``, metres.
    delta : float
        Body clearance δ, metres.
    unit : (S, 2) float64 ndarray
        The unit regular S-gon (``commflock.agents.geometry.voronoi._unit_polygon``).
    cos_half : float
        ``cos(π / S)``: the S-gon's inscribed radius over its circumradius.

    Returns
    -------
    region, shrunk : (K, 2) ndarrays
        W and W_δ before the line of sight, counter-clockwise, unclosed (metres).
    mirrored : bool
        Whether mirror neighbours were used.
    status : int
        ``OK``, or ``COINCIDENT`` when a neighbour sits at q (the reference raises).
    """
    qx, qy = q[0], q[1]
    m = nbrs.shape[0]
    mirrored = m > 0 and not _in_convex_hull(qx, qy, nbrs)
    count = m + (m if mirrored else 0) + 4
    hx, hy, hc = np.empty(count), np.empty(count), np.empty(count)
    for j in range(m):
        rx, ry = nbrs[j, 0] - qx, nbrs[j, 1] - qy
        dist = math.hypot(rx, ry)
        if dist == 0.0:
            return np.empty((0, 2)), np.empty((0, 2)), False, COINCIDENT
        nx, ny = rx / dist, ry / dist
        hx[j], hy[j], hc[j] = nx, ny, (nx * qx + ny * qy) + shares[j] * dist
    k = m
    if mirrored:
        for j in range(m):
            ax, ay = qx - nbrs[j, 0], qy - nbrs[j, 1]
            norm = math.hypot(ax, ay)
            mx, my = qx + d * ax / norm, qy + d * ay / norm
            rx, ry = mx - qx, my - qy
            dist = math.hypot(rx, ry)
            nx, ny = rx / dist, ry / dist
            hx[k], hy[k], hc[k] = nx, ny, (nx * qx + ny * qy) + 0.5 * dist
            k += 1
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    hx[k], hy[k], hc[k] = 1.0, 0.0, xmax
    hx[k + 1], hy[k + 1], hc[k + 1] = 0.0, 1.0, ymax
    hx[k + 2], hy[k + 2], hc[k + 2] = -1.0, 0.0, -xmin
    hx[k + 3], hy[k + 3], hc[k + 3] = 0.0, -1.0, -ymin
    if radius <= 0.0:
        return np.empty((0, 2)), np.empty((0, 2)), mirrored, OK
    sx, sy = _square(qx, qy, radius)
    px, py = _clip_convex(sx, sy, hx, hy, hc)
    if px.shape[0] < 3:
        return np.empty((0, 2)), np.empty((0, 2)), mirrored, OK
    # The half-planes W's square cell has a vertex on bound W_δ (see _disc_cells).
    tx, ty, tc = np.empty(count), np.empty(count), np.empty(count)
    t = 0
    for h in range(count):
        e = -np.inf
        for i in range(px.shape[0]):
            v = px[i] * hx[h] + py[i] * hy[h] - hc[h]
            if v > e:
                e = v
        if e >= -_TOUCH_TOL:
            tx[t], ty[t], tc[t] = hx[h], hy[h], hc[h] - delta
            t += 1
    shx, shy = _square_cell(qx, qy, radius - delta, unit, cos_half, tx[:t], ty[:t], tc[:t])
    if not _inside_disc(px, py, qx, qy, radius * cos_half):
        ex, ey, ec = _edge_halfplanes(px, py)
        dx, dy = _disc_polygon(qx, qy, radius, unit)
        px, py = _clip_convex(dx, dy, ex, ey, ec)
    return _ring(px, py), _ring(shx, shy), mirrored, OK


# ------------------------------------------------------- navigation function
@njit(cache=True)
def _blend(c00, c10, c01, c11, s, t):
    s1 = 1 - s
    return (c00 * s1 + c10 * s) * (1 - t) + (c01 * s1 + c11 * s) * t


@njit(cache=True)
def _cell_value(cells, ny, i, j, s, t):
    """Bilinear value in cell (i, j), inf if the cell is unusable."""
    row = i * (ny - 1) + j
    c00 = cells[row, 0]
    if math.isinf(c00):
        return np.inf
    return _blend(c00, cells[row, 1], cells[row, 2], cells[row, 3], s, t)


@njit(cache=True)
def _nf_point(x, y, ox, oy, xi, nx, ny, cells):
    """``NavigationFunction.numpy_values`` for one point: its cell's value, else a usable neighbour's
    when the point lies on their common side."""
    u = (x - ox) / xi
    v = (y - oy) / xi
    ru, rv = np.rint(u), np.rint(v)
    if abs(u - ru) < _SNAP:
        u = ru
    if abs(v - rv) < _SNAP:
        v = rv
    if not (u >= 0.0 and u <= nx - 1 and v >= 0.0 and v <= ny - 1):
        return np.inf
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    s, t = u - i, v - j
    out = _cell_value(cells, ny, i, j, s, t)
    if not math.isinf(out) or not (s == 0.0 or t == 0.0):
        return out
    if s == 0.0 and i >= 1:
        out = min(out, _cell_value(cells, ny, i - 1, j, 1.0, t))
    if t == 0.0 and j >= 1:
        out = min(out, _cell_value(cells, ny, i, j - 1, s, 1.0))
    if s == 0.0 and i >= 1 and t == 0.0 and j >= 1:
        out = min(out, _cell_value(cells, ny, i - 1, j - 1, 1.0, 1.0))
    return out


@njit(cache=True)
def nf_value(x, y, ox, oy, xi, nx, ny, cells):
    """:meth:`commflock.agents.geometry.navigation.NavigationFunction.value` at ``(x, y)``, metres.

    ``ox, oy``: grid origin (m); ``xi``: spacing (m); ``nx, ny``: node counts; ``cells``:
    the per-cell corner values ``(v00, v10, v01, v11)``, inf where unusable.
    """
    u = (x - ox) / xi
    v = (y - oy) / xi
    if abs(u - round(u)) < _SNAP:
        u = float(round(u))
    if abs(v - round(v)) < _SNAP:
        v = float(round(v))
    if not (0.0 <= u <= nx - 1 and 0.0 <= v <= ny - 1):
        return np.inf
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    best = np.inf
    for di in range(2):
        for dj in range(2):
            ii, jj = i - di, j - dj
            if ii < 0 or jj < 0:
                continue
            s, t = u - ii, v - jj
            if (di and s != 1.0) or (dj and t != 1.0):
                continue
            row = ii * (ny - 1) + jj
            if not math.isinf(cells[row, 0]):
                best = min(best, _blend(cells[row, 0], cells[row, 1], cells[row, 2], cells[row, 3], s, t))
    return best


@njit(cache=True)
def nf_grid(free, goal_node, xi):
    """``NavigationFunction.build`` from its free-cell mask: node values, usable cells, corner table.

    ``free``: (nx-1, ny-1) bool, the cells whose closed square meets no obstacle;
    ``goal_node``: the snapped goal's node ``i ny + j``; ``xi``: spacing (m). Breadth-first
    hop counts over the sides of free cells, so ``values`` is ``hops * xi`` (m), inf where
    unreachable: what Dijkstra on unit edges gives, to the bit. ``ok`` and ``cells`` are
    the usable mask and the corner table ``(v00, v10, v01, v11)`` of
    ``NavigationFunction.__post_init__`` (inf rows where unusable).
    """
    mx, my = free.shape
    nx, ny = mx + 1, my + 1
    hops = np.full((nx, ny), np.inf)
    queue = np.empty(nx * ny, dtype=np.int32)
    hops[goal_node // ny, goal_node % ny] = 0.0
    queue[0] = goal_node
    head, tail = 0, 1
    while head < tail:
        node = queue[head]
        head += 1
        i, j = node // ny, node % ny
        h = hops[i, j] + 1.0
        # A side is an edge when a free cell borders it: cells (i-1 or i, j) for the side
        # to (i, j+1), cells (i, j-1 or j) for the side to (i+1, j).
        if i + 1 < nx and hops[i + 1, j] == np.inf and ((j < my and free[i, j]) or (j > 0 and free[i, j - 1])):
            hops[i + 1, j] = h
            queue[tail] = node + ny
            tail += 1
        if i > 0 and hops[i - 1, j] == np.inf and ((j < my and free[i - 1, j]) or (j > 0 and free[i - 1, j - 1])):
            hops[i - 1, j] = h
            queue[tail] = node - ny
            tail += 1
        if j + 1 < ny and hops[i, j + 1] == np.inf and ((i < mx and free[i, j]) or (i > 0 and free[i - 1, j])):
            hops[i, j + 1] = h
            queue[tail] = node + 1
            tail += 1
        if j > 0 and hops[i, j - 1] == np.inf and ((i < mx and free[i, j - 1]) or (i > 0 and free[i - 1, j - 1])):
            hops[i, j - 1] = h
            queue[tail] = node - 1
            tail += 1
    for i in range(nx):
        for j in range(ny):
            hops[i, j] *= xi
    ok = np.zeros((mx, my), dtype=np.bool_)
    cells = np.full((mx * my, 4), np.inf)
    for i in range(mx):
        for j in range(my):
            c00, c10, c01, c11 = hops[i, j], hops[i + 1, j], hops[i, j + 1], hops[i + 1, j + 1]
            if free[i, j] and c00 < np.inf and c10 < np.inf and c01 < np.inf and c11 < np.inf:
                ok[i, j] = True
                row = i * my + j
                cells[row, 0] = c00
                cells[row, 1] = c10
                cells[row, 2] = c01
                cells[row, 3] = c11
    return hops, ok, cells


# ------------------------------------------------------------------ centroid
@njit(cache=True)
def nf_points(pts, ox, oy, xi, nx, ny, cells):
    """``NavigationFunction.__call__`` on an (M, 2) array of points: NF, metres."""
    out = np.empty(pts.shape[0])
    for i in range(pts.shape[0]):
        out[i] = _nf_point(pts[i, 0], pts[i, 1], ox, oy, xi, nx, ny, cells)
    return out


@njit(cache=True)
def _fan(region):
    """``commflock.agents.geometry.centroid.fan_triangles``: (mean vertex, v_k, v_k+1) for each edge."""
    k = region.shape[0]
    mx, my = 0.0, 0.0
    for i in range(k):
        mx += region[i, 0]
        my += region[i, 1]
    mx, my = mx / k, my / k
    tris = np.empty((k, 3, 2))
    for e in range(k):
        f = e + 1 if e + 1 < k else 0
        tris[e, 0, 0], tris[e, 0, 1] = mx, my
        tris[e, 1, 0], tris[e, 1, 1] = region[e, 0], region[e, 1]
        tris[e, 2, 0], tris[e, 2, 1] = region[f, 0], region[f, 1]
    return tris


@njit(cache=True)
def triangles_centroid(tris, panel, ga, gb, gw, k_phi, ox, oy, xi, nx, ny, cells):
    """NF-weighted centroid of a union of triangles by collapsed Gauss panels.

    The quadrature of ``commflock.agents.geometry.centroid.quadrature_nodes`` (apex opposite the shortest
    side, ``ceil(side / panel)`` panels each way), the weight ``φ = exp(-k_φ NF)`` scaled
    by its largest value, nodes where NF is inf weighing nothing.

    Parameters
    ----------
    tris : (T, 3, 2) float64 ndarray
        Triangles, metres.
    panel : float
        Quadrature panel size, metres.
    ga, gb, gw : (G,) float64 ndarrays
        Tensor Gauss rule on the unit square (``commflock.agents.geometry.centroid.tensor_gauss_rule``).
    k_phi : float
        Weight exponent of φ, 1/m.
    ox, oy, xi, nx, ny, cells
        The navigation function, as in :func:`nf_value`.

    Returns
    -------
    cx, cy : float
        The centroid, metres.
    status : int
        ``CENTROID_OK``; ``CENTROID_NO_AREA`` when the triangles have none (the
        reference's NaN); ``CENTROID_NO_FINITE`` when NF is inf at every node, or
        ``CENTROID_NO_NODES`` without triangles (the caller takes the area centroid).
    """
    t = tris.shape[0]
    if t == 0:
        return np.nan, np.nan, CENTROID_NO_NODES
    g = ga.shape[0]
    length = np.empty(3)
    nu_of, nv_of, apex_of = np.empty(t, np.int64), np.empty(t, np.int64), np.empty(t, np.int64)
    total = 0
    for e in range(t):  # first pass: panel counts
        for s in range(3):  # side s is opposite vertex s
            b, c = (s + 1) % 3, (s + 2) % 3
            length[s] = math.hypot(tris[e, c, 0] - tris[e, b, 0], tris[e, c, 1] - tris[e, b, 1])
        apex = 0
        for s in range(1, 3):
            if length[s] < length[apex]:
                apex = s
        long_side = max(length[(apex + 1) % 3], length[(apex + 2) % 3])
        nu_of[e] = max(1, int(math.ceil(long_side / panel - 1e-9)))
        nv_of[e] = max(1, int(math.ceil(length[apex] / panel - 1e-9)))
        apex_of[e] = apex
        total += nu_of[e] * nv_of[e] * g
    xs, ys, ws, fs = np.empty(total), np.empty(total), np.empty(total), np.empty(total)
    p = 0
    fmin = np.inf
    area_total = 0.0
    for e in range(t):
        apex = apex_of[e]
        after, opposite = (apex + 1) % 3, (apex + 2) % 3
        ax, ay = tris[e, apex, 0], tris[e, apex, 1]
        abx, aby = tris[e, after, 0] - ax, tris[e, after, 1] - ay
        bcx, bcy = tris[e, opposite, 0] - tris[e, after, 0], tris[e, opposite, 1] - tris[e, after, 1]
        area = 0.5 * abs(abx * bcy - aby * bcx)
        area_total += area
        nu, nv = nu_of[e], nv_of[e]
        scale = 2.0 * area / (nu * nv)
        for cell in range(nu * nv):
            iu = cell // nv
            iv = cell - iu * nv
            for r in range(g):
                u = (iu + ga[r]) / nu
                uv = u * ((iv + gb[r]) / nv)
                x = ax + u * abx + uv * bcx
                y = ay + u * aby + uv * bcy
                xs[p], ys[p], ws[p] = x, y, scale * u * gw[r]
                fv = _nf_point(x, y, ox, oy, xi, nx, ny, cells)
                fs[p] = fv
                if fv < fmin:
                    fmin = fv
                p += 1
    if not area_total > 0.0:
        return np.nan, np.nan, CENTROID_NO_AREA
    if math.isinf(fmin):
        return np.nan, np.nan, CENTROID_NO_FINITE
    sw, sx, sy = 0.0, 0.0, 0.0
    for i in range(total):
        if math.isinf(fs[i]):
            continue
        w = ws[i] * math.exp(-k_phi * (fs[i] - fmin))
        sw += w
        sx += w * xs[i]
        sy += w * ys[i]
    return sx / sw, sy / sw, CENTROID_OK


@njit(cache=True)
def fan_centroid(region, panel, ga, gb, gw, k_phi, ox, oy, xi, nx, ny, cells):
    """:func:`triangles_centroid` of a convex polygon's fan (counter-clockwise, unclosed)."""
    if region.shape[0] < 3:
        return np.nan, np.nan, CENTROID_NO_NODES
    return triangles_centroid(_fan(region), panel, ga, gb, gw, k_phi, ox, oy, xi, nx, ny, cells)


# ---------------------------------------------------------------- projection
@njit(cache=True)
def _sq(dx, dy):
    return dx * dx + dy * dy


@njit(cache=True)
def _in_poly(hx, hy, hc, x, y):
    for k in range(hx.shape[0]):
        if hx[k] * x + hy[k] * y - hc[k] > _INSIDE_TOL:
            return False
    return True


@njit(cache=True)
def _nearest_on_ring(poly, x, y):
    """Closest point to (x, y) on the closed polyline ``poly``."""
    n = poly.shape[0]
    best, bx, by = np.inf, 0.0, 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ax, ay = poly[i, 0], poly[i, 1]
        tx, ty = poly[j, 0] - ax, poly[j, 1] - ay
        tt = tx * tx + ty * ty
        lam = ((x - ax) * tx + (y - ay) * ty) / tt if tt > 0 else 0.0
        lam = min(max(lam, 0.0), 1.0)
        cx, cy = ax + lam * tx, ay + lam * ty
        ex, ey = cx - x, cy - y
        d2 = ex * ex + ey * ey
        if d2 < best:
            best, bx, by = d2, cx, cy
    return bx, by


@njit(cache=True)
def disc_projection(poly, q, r, c):
    """Emptiness of ``D = P ∩ B(q, r)`` and the point of D closest to c.

    Parameters
    ----------
    poly : (K, 2) float64 ndarray
        Convex polygon P, counter-clockwise, unclosed, metres.
    q : (2,) float64 ndarray
        Disc centre, metres.
    r : float
        Disc radius, metres.
    c : (2,) float64 ndarray
        The point to project, metres.

    Returns
    -------
    empty : bool
    x, y : float
        The projection (meaningless when ``empty``), metres.
    """
    hx, hy, hc = _edge_halfplanes(*_columns(poly))
    qx, qy = q[0], q[1]
    rr = (r + _INSIDE_TOL) * (r + _INSIDE_TOL)
    if _in_poly(hx, hy, hc, qx, qy):
        empty = not (0.0 <= rr)
    else:
        ex, ey = _nearest_on_ring(poly, qx, qy)
        empty = not _sq(ex - qx, ey - qy) <= rr
    if empty:
        return True, qx, qy
    px, py = c[0], c[1]
    pin = _in_poly(hx, hy, hc, px, py)
    if pin and _sq(px - qx, py - qy) <= rr:
        return False, px, py
    dx, dy = px - qx, py - qy
    nd = math.hypot(dx, dy)
    if nd > 0.0:
        k = r / nd
        bx, by = qx + k * dx, qy + k * dy
        if _in_poly(hx, hy, hc, bx, by):
            return False, bx, by
    if pin:
        ppx, ppy = px, py
    else:
        ppx, ppy = _nearest_on_ring(poly, px, py)
    if _sq(ppx - qx, ppy - qy) <= rr:
        return False, ppx, ppy
    # Both boundaries active: the nearest crossing of the circle with an edge of P.
    cross = _crossings(poly, qx, qy, r)
    best, bx, by = np.inf, ppx, ppy
    for i in range(cross.shape[0]):
        d2 = _sq(cross[i, 0] - px, cross[i, 1] - py)
        if d2 < best:
            best, bx, by = d2, cross[i, 0], cross[i, 1]
    return False, bx, by


@njit(cache=True)
def _ring_samples(poly, spacing):
    """``commflock.agents.flocking.step.polygons._ring_samples``: every edge cut into ``ceil(length / spacing)`` parts."""
    n = poly.shape[0]
    counts = np.empty(n, np.int64)
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        counts[i] = max(1, int(math.ceil(math.hypot(poly[j, 0] - poly[i, 0], poly[j, 1] - poly[i, 1]) / spacing)))
    total = 0
    for i in range(n):
        total += counts[i]
    out = np.empty((total, 2))
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        tx, ty = poly[j, 0] - poly[i, 0], poly[j, 1] - poly[i, 1]
        for k in range(counts[i]):
            frac = k / counts[i]
            out[m, 0], out[m, 1] = poly[i, 0] + frac * tx, poly[i, 1] + frac * ty
            m += 1
    return out


@njit(cache=True)
def _crossings(poly, qx, qy, r):
    """The circle's crossings with P's edges, minus-sign roots of all edges first."""
    n = poly.shape[0]
    out = np.empty((2 * n, 2))
    m = 0
    for sign in (-1.0, 1.0):
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            ax, ay = poly[i, 0], poly[i, 1]
            tx, ty = poly[j, 0] - ax, poly[j, 1] - ay
            fx, fy = ax - qx, ay - qy
            aa = tx * tx + ty * ty
            bb = 2.0 * (fx * tx + fy * ty)
            cc = (fx * fx + fy * fy) - r * r
            disc = bb * bb - 4.0 * aa * cc
            if not (disc >= 0.0 and aa > 0.0):
                continue
            lam = (-bb + sign * math.sqrt(disc)) / (2.0 * aa)
            if lam >= 0.0 and lam <= 1.0:
                out[m, 0], out[m, 1] = ax + lam * tx, ay + lam * ty
                m += 1
    return out[:m]


@njit(cache=True)
def _boundary_paths(poly, hx, hy, hc, qx, qy, r, rr, spacing):
    """``_PolygonDiscSet.boundary_paths``: P's edges inside the disc, the arc inside P, crossings."""
    edge = _ring_samples(poly, spacing)
    inside = np.empty((edge.shape[0], 2))
    m = 0
    for i in range(edge.shape[0]):
        if _sq(edge[i, 0] - qx, edge[i, 1] - qy) <= rr:
            inside[m, 0], inside[m, 1] = edge[i, 0], edge[i, 1]
            m += 1
    edge = inside[:m].copy()
    k = max(8, int(math.ceil(2.0 * np.pi * r / spacing)))
    arc = np.empty((k, 2))
    m = 0
    for i in range(k):
        a = 2.0 * np.pi * i / k
        x, y = qx + r * math.cos(a), qy + r * math.sin(a)
        if _in_poly(hx, hy, hc, x, y):
            arc[m, 0], arc[m, 1] = x, y
            m += 1
    return edge, arc[:m].copy(), _crossings(poly, qx, qy, r)


@njit(cache=True)
def _extreme(poly, column, sign):
    """Largest (``sign`` 1) or smallest (-1) entry of a column of ``poly``: NaN if any is NaN.

    As numba's ``ndarray.max``/``.min``, whose generic reductions cost a second of
    compilation.
    """
    if poly.shape[0] == 0:
        raise ValueError("zero-size array to reduction operation which has no identity")
    best = poly[0, column]
    for i in range(poly.shape[0]):
        v = poly[i, column]
        if v != v:
            return v
        if sign * v > sign * best:
            best = v
    return best


@njit(cache=True)
def disc_search(poly, q, r, c, p0, bound, h, ox, oy, xi, nx, ny, cells):
    """Sampled minimiser of ``||x - c||`` over ``{x ∈ P ∩ B(q, r) : NF(x) < bound}``.

    ``commflock.agents.flocking.step.search._search`` on the convex D of :func:`disc_projection`: a grid of
    spacing h aligned on q, 33 points on the segment q–p0 and D's boundary every h/2;
    then a 17 × 17 grid of spacing h/8 around the best and the boundary near it cut into
    eighths. The first of equally near candidates wins, in the reference's order.

    Returns
    -------
    found : bool
        Whether any sample is feasible.
    x, y : float
        The best feasible sample, metres.
    """
    hx, hy, hc = _edge_halfplanes(*_columns(poly))
    qx, qy, cx, cy = q[0], q[1], c[0], c[1]
    rr = (r + _INSIDE_TOL) * (r + _INSIDE_TOL)
    x0, y0 = max(_extreme(poly, 0, -1.0), qx - r), max(_extreme(poly, 1, -1.0), qy - r)
    x1, y1 = min(_extreme(poly, 0, 1.0), qx + r), min(_extreme(poly, 1, 1.0), qy + r)
    best = np.array([np.inf, 0.0, 0.0])  # squared distance, x, y

    def consider(x, y, best):
        if _nf_point(x, y, ox, oy, xi, nx, ny, cells) < bound:
            d2 = _sq(x - cx, y - cy)
            if d2 < best[0]:
                best[0], best[1], best[2] = d2, x, y

    for i in range(int(math.floor((x0 - qx) / h)), int(math.ceil((x1 - qx) / h)) + 1):
        gx = qx + h * float(i)
        for j in range(int(math.floor((y0 - qy) / h)), int(math.ceil((y1 - qy) / h)) + 1):
            gy = qy + h * float(j)
            if _in_poly(hx, hy, hc, gx, gy) and _sq(gx - qx, gy - qy) <= rr:
                consider(gx, gy, best)
    for i in range(33):
        t = i * (1.0 / 32.0)
        consider(qx + t * (p0[0] - qx), qy + t * (p0[1] - qy), best)
    edge, arc, cross = _boundary_paths(poly, hx, hy, hc, qx, qy, r, rr, 0.5 * h)
    for path in (edge, arc, cross):
        for i in range(path.shape[0]):
            consider(path[i, 0], path[i, 1], best)
    if math.isinf(best[0]):
        return False, qx, qy
    bx, by = best[1], best[2]
    fine = h / 8.0
    better = np.array([np.inf, 0.0, 0.0])
    for i in range(17):
        wx = bx + fine * float(i - 8)
        for j in range(17):
            wy = by + fine * float(j - 8)
            if _in_poly(hx, hy, hc, wx, wy) and _sq(wx - qx, wy - qy) <= rr:
                consider(wx, wy, better)
    consider(bx, by, better)
    reach = 1.5 * h
    for path in (edge, arc, cross):
        n = path.shape[0]
        if n < 2:
            continue
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            ax, ay, ex, ey = path[i, 0], path[i, 1], path[j, 0], path[j, 1]
            if max(abs(ax - bx), abs(ay - by)) <= reach or max(abs(ex - bx), abs(ey - by)) <= reach:
                for f in range(1, 8):
                    consider(ax + (f / 8.0) * (ex - ax), ay + (f / 8.0) * (ey - ay), better)
    if math.isinf(better[0]):
        return True, bx, by
    return True, better[1], better[2]


STEP_OK, STEP_REFERENCE = 0, 1  # open_step status: done, or the Python path must decide
METHOD_NONE, METHOD_CENTROID, METHOD_SEARCH = 0, 1, 2  # open_step method: FlockingStep.method


@njit(cache=True)
def _usable_within(x0, y0, x1, y1, gbounds, ox, oy, xi, usable):
    """``NavigationFunction.usable_within`` over its ``cell_ok`` array ``usable``."""
    if not (x0 >= gbounds[0] and y0 >= gbounds[1] and x1 <= gbounds[2] and y1 <= gbounds[3]):
        return False
    ni, nj = usable.shape
    i0 = max(int((x0 - ox) / xi) - 1, 0)
    j0 = max(int((y0 - oy) / xi) - 1, 0)
    i1 = min(int((x1 - ox) / xi) + 2, ni)
    j1 = min(int((y1 - oy) / xi) + 2, nj)
    for i in range(i0, i1):
        for j in range(j0, j1):
            if not usable[i, j]:
                return False
    return True


@njit(cache=True)
def open_step(q, nbrs, bounds, unit, ga, gb, gw, usable, gbounds, cells, nx, ny, consts):
    """One whole step of Algorithm 2 for an agent with no obstacle in view.

    The kernels above in the order ``commflock.agents.flocking.step.waypoint.flocking_step`` calls them —
    :func:`open_cells`, :func:`fan_centroid` (where NF is usable over W), then the
    projection and, when (4.5) fails there, the search — with no Python between them:
    per step the glue between five kernel calls (argument checks, small arrays, the
    NF grid unpacked four times) had cost the interpreter as much as the kernels.

    Parameters
    ----------
    q, nbrs, bounds, unit
        As :func:`open_cells` (every neighbour's share is 0.5: nobody yields).
    ga, gb, gw
        As :func:`fan_centroid`.
    usable : (I, J) bool ndarray
        ``NavigationFunction.cell_ok``.
    gbounds : (4,) float64 ndarray
        ``NavigationFunction.bounds``, metres.
    cells, nx, ny
        The navigation function (``NavigationFunction.grid``).
    consts : (13,) float64 ndarray
        ``d, radius, delta, cos_half`` (as :func:`open_cells`), ``panel, k_phi`` (as
        :func:`fan_centroid`), the step bound ``u_max (1 - 1e-9)``, the required NF
        decrease ε (4.5), ``yielding`` (1: (4.5) becomes ``NF < inf``), the search grid
        spacing, and the grid's ``ox, oy, xi``: one array, because each argument costs
        the dispatcher a type check per call.

    Returns
    -------
    status : int
        ``STEP_OK``, or ``STEP_REFERENCE`` when the Python path must take the step
        (non-finite input, a neighbour at q, ``k_φ = 0``, NF not usable over W, no
        finite NF at any node); the other values are then meaningless.
    region, shrunk : (K, 2) ndarrays
        W and W_δ, as :func:`open_cells`.
    mirrored : bool
    cx, cy : float
        c(W), metres (NaN when W has no area).
    stayed : bool
    wx, wy : float
        The waypoint, metres.
    nf_q, nf_w : float
        NF at q and at the waypoint, metres.
    method : int
        ``METHOD_NONE``, ``METHOD_CENTROID`` or ``METHOD_SEARCH``.
    """
    none = np.empty((0, 2))
    nan = np.nan
    d, radius, delta, cos_half, panel, k_phi, u_eff, epsilon = consts[0], consts[1], consts[2], consts[3], \
        consts[4], consts[5], consts[6], consts[7]
    yielding, h, ox, oy, xi = consts[8] != 0.0, consts[9], consts[10], consts[11], consts[12]
    shares = np.empty(nbrs.shape[0])
    for j in range(nbrs.shape[0]):
        shares[j] = 0.5
    finite = math.isfinite(q[0]) and math.isfinite(q[1])
    for j in range(nbrs.shape[0]):
        finite = finite and math.isfinite(nbrs[j, 0]) and math.isfinite(nbrs[j, 1])
    if not finite or k_phi == 0.0:
        return STEP_REFERENCE, none, none, False, nan, nan, False, nan, nan, nan, nan, METHOD_NONE
    region, shrunk, mirrored, status = open_cells(q, nbrs, shares, d, bounds, radius, delta, unit, cos_half)
    if status != OK or region.shape[0] < 3:
        return STEP_REFERENCE, none, none, False, nan, nan, False, nan, nan, nan, nan, METHOD_NONE
    x0, y0, x1, y1 = region[0, 0], region[0, 1], region[0, 0], region[0, 1]
    for i in range(1, region.shape[0]):
        x0, x1 = min(x0, region[i, 0]), max(x1, region[i, 0])
        y0, y1 = min(y0, region[i, 1]), max(y1, region[i, 1])
    if not _usable_within(x0, y0, x1, y1, gbounds, ox, oy, xi, usable):
        return STEP_REFERENCE, none, none, False, nan, nan, False, nan, nan, nan, nan, METHOD_NONE
    cx, cy, cstatus = fan_centroid(region, panel, ga, gb, gw, k_phi, ox, oy, xi, nx, ny, cells)
    if cstatus == CENTROID_NO_AREA:
        cx, cy = nan, nan
    elif cstatus != CENTROID_OK:
        return STEP_REFERENCE, none, none, False, nan, nan, False, nan, nan, nan, nan, METHOD_NONE
    nf_q = nf_value(q[0], q[1], ox, oy, xi, nx, ny, cells)
    if shrunk.shape[0] < 3 or not (math.isfinite(cx) and math.isfinite(cy)):
        return STEP_OK, region, shrunk, mirrored, cx, cy, True, q[0], q[1], nf_q, nf_q, METHOD_NONE
    c = np.array([cx, cy])
    empty, px, py = disc_projection(shrunk, q, u_eff, c)
    if empty:
        return STEP_OK, region, shrunk, mirrored, cx, cy, True, q[0], q[1], nf_q, nf_q, METHOD_NONE
    nf_w = nf_value(px, py, ox, oy, xi, nx, ny, cells)
    if math.isfinite(nf_q):
        bound = np.inf if yielding else nf_q - epsilon
        if not nf_w < bound:
            ok, fx, fy = disc_search(shrunk, q, u_eff, c, np.array([px, py]), bound, h, ox, oy, xi, nx, ny, cells)
            if not ok:
                return STEP_OK, region, shrunk, mirrored, cx, cy, True, q[0], q[1], nf_q, nf_q, METHOD_NONE
            return (STEP_OK, region, shrunk, mirrored, cx, cy, False, fx, fy, nf_q,
                    nf_value(fx, fy, ox, oy, xi, nx, ny, cells), METHOD_SEARCH)
    return STEP_OK, region, shrunk, mirrored, cx, cy, False, px, py, nf_q, nf_w, METHOD_CENTROID


def _cache_is_cold() -> bool:
    """Some public kernel has no entry in numba's cache for this source and machine.

    Numba keys its index on the SHA-256 of ``kernels.py``'s bytes and its own version, and
    each entry on the CPU it was compiled for, so neither an entry from other code nor one
    built for another CPU (a wheel's, say) counts. When the index cannot be read (numba's
    internals differ) the cache counts as cold: the helpers then load, not compile.
    """
    try:
        machine = open_cells.targetctx.codegen().magic_tuple()
        return not all(any(key[1] == machine for key in kernel._cache._cache_file._load_index())
                       for kernel in _PUBLIC)
    except (AttributeError, OSError, EOFError, ValueError, TypeError, IndexError):
        return True


_UNIT = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1)
_Q = np.array([0.5, 0.5])
_NBRS = np.array([[1.5, 0.5], [0.5, 1.5], [-0.5, 0.2]])
_CELLS = np.zeros((1, 4))
_GAUSS = np.array([0.25, 0.75])
_REGION = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
_SHRUNK = np.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9], [0.1, 0.9]])


def _warm_cells() -> None:
    """Compile :func:`open_cells` (with its clipping helpers) and :func:`disc_projection`.

    About half the compile work; the other half is :func:`_warm_rest`.
    """
    open_cells(_Q, _NBRS, np.full(3, 0.5), 1.0, np.array([-5.0, -5.0, 5.0, 5.0]), 1.0, 0.1, _UNIT,
               math.cos(math.pi / 8))
    disc_projection(_SHRUNK, _Q, 0.3, np.array([2.0, 2.0]))


def _warm_rest() -> None:
    """Compile the public kernels that :func:`_warm_cells` and :func:`_warm_open_step` do not.

    The polygons are typed as :func:`open_cells` returns them ((K, 2) C-ordered float64),
    so this needs no result of it and can run beside :func:`_warm_cells`. (A helper that
    both halves call is compiled by both: it is small.)
    """
    fan_centroid(_REGION, 0.2, _GAUSS, _GAUSS, _GAUSS, 1.0, -10.0, -10.0, 20.0, 2, 2, _CELLS)
    triangles_centroid(np.zeros((1, 3, 2)), 0.2, _GAUSS, _GAUSS, _GAUSS, 1.0, -10.0, -10.0, 20.0, 2, 2, _CELLS)
    nf_points(_REGION, -10.0, -10.0, 20.0, 2, 2, _CELLS)
    disc_search(_SHRUNK, _Q, 0.3, np.array([2.0, 2.0]), _Q.copy(), 1.0, 0.03, -10.0, -10.0, 20.0, 2, 2, _CELLS)
    nf_value(0.5, 0.5, -10.0, -10.0, 20.0, 2, 2, _CELLS)
    nf_grid(np.ones((1, 1), dtype=np.bool_), 0, 20.0)


def _warm_open_step() -> None:
    """Compile :func:`open_step`, which calls the kernels of both halves (so it comes last)."""
    open_step(_Q, _NBRS, np.array([-5.0, -5.0, 5.0, 5.0]), _UNIT, _GAUSS, _GAUSS, _GAUSS,
              np.ones((1, 1), dtype=np.bool_), np.array([-10.0, -10.0, 10.0, 10.0]), _CELLS, 2, 2,
              np.array([1.0, 1.0, 0.1, math.cos(math.pi / 8), 0.2, 1.0, 0.3, 0.01, 0.0, 0.03, -10.0, -10.0, 20.0]))


def _fork_helper(work: Callable[[], None]) -> int | None:
    """Run ``work`` in a forked child, which exits after it; its pid, or None when not forked.

    Forked only from a single-threaded process on more than one core: a fork beside other
    threads could inherit a lock one of them holds, and on one core it gains nothing.
    """
    if len(os.sched_getaffinity(0)) < 2 or threading.active_count() > 1:
        return None
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            work()
            code = 0
        finally:
            os._exit(code)
    return pid


def _cells_then_open_step(after: int) -> None:
    """:func:`_warm_cells`, then, once the other helper has exited, :func:`_warm_open_step`.

    ``after`` is the read end of a pipe whose write end only the other helper holds, so
    its end of file is that helper's exit: its kernels are then in the cache, and
    :func:`open_step` loads them rather than compiling them a second time.
    """
    _warm_cells()
    while os.read(after, 512):
        pass
    _warm_open_step()


def _compile_in_helpers() -> None:
    """Compile every kernel into numba's cache in two forked helpers, and wait for them.

    One compiles :func:`_warm_rest`, the other :func:`_warm_cells` and then
    :func:`open_step` on top of both (halves of about equal CPU). This process compiles
    nothing, so the fork server that calls it holds the kernels as a later run loads
    them from the cache: a compile leaves 56–81 MB and 70 000–95 000 objects behind
    (bench/README.md), which every agent forked from it would inherit and its garbage
    collector walk.
    """
    done_r, done_w = os.pipe()
    rest = _fork_helper(_warm_rest)
    os.close(done_w)  # now held by the rest's helper alone
    cells = None if rest is None else _fork_helper(functools.partial(_cells_then_open_step, done_r))
    os.close(done_r)
    for pid in (rest, cells):
        if pid is None:
            continue
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:  # reaped by someone else: its part is in the cache or compiled below
            pass


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel for the argument types a step uses.

    The first time after an install the kernels compile in two forked helpers on two
    cores where there are (:func:`_compile_in_helpers`; bench/README.md has the
    figures), then this process loads them all from the cache, as every later run does.
    Whatever a helper did not leave in the cache (it failed, the cache is not writable,
    one core) this process compiles itself; the machine code is the same either way. A
    terminal is told of the compile, rather than left wondering why a run has not started.
    """
    if _cache_is_cold():
        if sys.stderr.isatty():
            print("commflock: compiling the flocking kernels (once; numba caches them)...", file=sys.stderr,
                  flush=True)
        _compile_in_helpers()
    _warm_cells()
    _warm_rest()
    _warm_open_step()
    # No compiling behind a robot's back: an argument of another type (a non-contiguous
    # array, say) is a TypeError in the tests, not seconds of compilation mid-run.
    for kernel in _PUBLIC:
        kernel.disable_compile()


_PUBLIC = (open_cells, fan_centroid, triangles_centroid, disc_projection, disc_search, nf_value, nf_points, nf_grid,
           open_step)
warm_up()
