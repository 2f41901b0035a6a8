"""The NF-weighted centroid of the safe region (thesis (4.2))."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from commflock.agents.flocking.step.params import FlockingParams, SafeRegion
from commflock.agents.flocking.step.polygons import _convex_centroid
from commflock.agents.geometry.centroid import fan_triangles, quadrature_nodes, tensor_gauss_rule, triangulate
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.lazy import lazy_module

__all__ = ["region_centroid"]

kernels = lazy_module("commflock.agents.flocking.kernels")  # numba loads on the first compiled step


_GAUSS = tensor_gauss_rule(2)  # the rule quadrature_nodes uses by default


def _compiled_centroid(sr: SafeRegion, nav: NavigationFunction, params: FlockingParams,
                       tris: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """:func:`region_centroid` (``k_φ > 0``) by the kernels: over ``tris`` (T, 3, 2) when
    given, else over the fan of the convex ``sr.region_xy``."""
    if tris is None:
        cx, cy, status = kernels.fan_centroid(sr.region_xy, params.panel, *_GAUSS, float(params.k_phi), *nav.grid())
    else:
        cx, cy, status = kernels.triangles_centroid(tris, params.panel, *_GAUSS, float(params.k_phi), *nav.grid())
    if status == kernels.CENTROID_OK:
        return np.array([cx, cy])
    if status == kernels.CENTROID_NO_AREA:
        return np.full(2, np.nan)
    cc = sr.region.centroid  # NF is inf at every node: the area centroid
    return np.array([cc.x, cc.y])


def region_centroid(
    sr: SafeRegion, nav: NavigationFunction, params: FlockingParams
) -> NDArray[np.float64]:
    """Weighted centroid ``c(W)`` of eq. (4.3), ``φ = exp(-k_φ NF)``, over the unshrunk W.

    NF is infinite (φ = 0) on cells that touch obstacles or are unreachable; W is cut
    by :meth:`NavigationFunction.blocked_region` first so the quadrature never straddles
    that jump, then integrated with :func:`commflock.agents.geometry.centroid.quadrature_nodes` at panel
    size ``params.panel``. φ is scaled by ``exp(k_φ min NF)`` over the nodes to avoid
    underflow (the centroid does not depend on the scale). With ``k_φ = 0`` the exact
    area centroid is returned.

    Parameters
    ----------
    sr : SafeRegion
        From :func:`safe_region`.
    nav : NavigationFunction
    params : FlockingParams

    Returns
    -------
    (2,) ndarray
        c(W), metres; NaN when W is empty. If all of W has NF = inf, the area centroid.
    """
    if params.compiled and sr.convex and params.k_phi != 0.0 and sr.region_xy.shape[0] >= 3:
        lo, hi = sr.region_xy.min(axis=0), sr.region_xy.max(axis=0)
        if nav.usable_within(lo[0], lo[1], hi[0], hi[1]):  # the open field: no shapely at all
            return _compiled_centroid(sr, nav, params)
    w = sr.region
    if w.is_empty or w.area <= 0.0:
        return np.full(2, np.nan)
    if params.k_phi == 0.0:
        if sr.convex:
            return _convex_centroid(sr.region_xy)
        cc = w.centroid
        return np.array([cc.x, cc.y])
    # NF is inf (φ = 0) outside the usable grid cells: integrate over W minus that part,
    # so the quadrature never straddles the jump.
    gx0, gy0, gx1, gy1 = nav.bounds
    x0, y0, x1, y1 = w.bounds
    cut = False
    if not nav.usable_within(x0, y0, x1, y1):  # else W misses that part (cheap grid test)
        blocked = nav.blocked_region()
        cut = not (x0 >= gx0 and y0 >= gy0 and x1 <= gx1 and y1 <= gy1)
        if not cut and not blocked.is_empty:
            cut = blocked.intersects(w)
    if cut:
        wc = w.intersection(shapely.box(gx0, gy0, gx1, gy1))
        if not blocked.is_empty:
            wc = wc.difference(blocked)
        tris = triangulate(wc)
    elif sr.convex:
        if params.compiled:
            return _compiled_centroid(sr, nav, params)
        tris = fan_triangles(sr.region_xy)
    else:
        tris = triangulate(w)
    if params.compiled:
        return _compiled_centroid(sr, nav, params, np.ascontiguousarray(tris, dtype=float))
    nodes, area = quadrature_nodes(tris, params.panel)
    if nodes.shape[0] == 0:
        cc = w.centroid
        return np.array([cc.x, cc.y])
    f = nav(nodes)
    finite = np.isfinite(f)
    if finite.all():
        phi = np.exp(-params.k_phi * (f - f.min()))
    elif not finite.any():
        cc = w.centroid
        return np.array([cc.x, cc.y])
    else:
        phi = np.where(finite, np.exp(-params.k_phi * (np.where(finite, f, 0.0) - f[finite].min())), 0.0)
    wts = area * phi
    return (wts @ nodes) / wts.sum()
