"""The mission's chart (contract v1.2): keep-out areas and the water's depth, in the local frame.

What a vehicle may not enter is the keep-out areas and, where the depth is known, the water
shallower than it needs. Depth between soundings is linear over their Delaunay triangulation
(scipy's Qhull, as the contract says); outside the triangulation's hull it is unknown, and
unknown water is not forbidden (the plan says so in its notes).

The shallow region for a depth `d` is computed exactly from that interpolation: every triangle
is clipped by the plane `depth < d` (a triangle, a quadrilateral, or nothing), and the pieces
are merged. A chart is built once per compiled mission; its regions and graphs are cached per
depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from scipy.spatial import Delaunay, QhullError
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from ..models.mission import Mission
from .geo import LocalFrame
from .seagraph import SeaGraph

# the contract's rule: a path may not enter a keep-out area shrunk by this much
KEEP_OUT_SHRINK_M = 1.0
# depth is checked with this tolerance by the contract's reading; we keep to half of it
DEPTH_TOL_M = 0.05
# surveys work up to this close to what is forbidden (the swath reaches the rest)
SURVEY_CLEARANCE_M = 1.5
EMPTY = shapely.Polygon()
SLIVER_M = 0.5


@dataclass(frozen=True)
class Zone:
    id: str
    reason: str
    geom: BaseGeometry  # local metres

    @cached_property
    def inner(self) -> BaseGeometry:
        """The area shrunk by the contract's metre: a point in it is inside the keep-out area."""
        return self.geom.buffer(-KEEP_OUT_SHRINK_M)


@dataclass
class Chart:
    frame: LocalFrame
    zones: list[Zone]
    sounding_xy: np.ndarray  # (N, 2) local metres
    sounding_depth: np.ndarray  # (N,)
    margin_m: float
    _regions: dict[float, BaseGeometry] = field(default_factory=dict, repr=False)
    _graphs: dict[tuple[float, float], SeaGraph] = field(default_factory=dict, repr=False)

    @classmethod
    def of(cls, mission: Mission, frame: LocalFrame) -> Chart:
        zones = [
            Zone(z.id, z.reason, shapely.make_valid(frame.geom_to_xy(z.area.to_shapely())))
            for z in mission.keep_out or []
        ]
        pts = np.asarray(mission.depth.soundings if mission.depth else [], dtype=float).reshape(-1, 3)
        xy = frame.to_xy_array(pts[:, :2].tolist()) if len(pts) else np.zeros((0, 2))
        return cls(frame, zones, xy, pts[:, 2].copy(), float(mission.settings.keep_out_margin_m))

    # -- what the chart knows ---------------------------------------------------------------
    @property
    def empty(self) -> bool:
        return not self.zones and not self.knows_depth

    @property
    def knows_depth(self) -> bool:
        return self._tri is not None

    @cached_property
    def _tri(self):  # scipy.spatial.Delaunay | None
        if len(self.sounding_xy) < 3:
            return None
        try:
            return Delaunay(self.sounding_xy)
        except QhullError:  # all soundings on a line: no triangle, no known depth
            return None

    @cached_property
    def hull(self) -> BaseGeometry:
        """Where depth is known."""
        if self._tri is None:
            return EMPTY
        return shapely.MultiPoint(self.sounding_xy[self._tri.convex_hull.ravel()]).convex_hull

    @cached_property
    def _triangles(self) -> shapely.STRtree:
        # point location by an R-tree of the triangles: scipy's find_simplex first computes every
        # simplex's barycentric transform (0.8 s for the 26,000 triangles of the APDL soundings)
        simp = self._tri.simplices
        return shapely.STRtree(shapely.polygons(self.sounding_xy[simp]))

    def depth_at(self, xy: np.ndarray) -> np.ndarray:
        """Depth (m) at local points (N, 2), NaN where unknown."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.full(len(xy), np.nan)
        if self._tri is None or not len(xy):
            return out
        pi, ti = self._triangles.query(shapely.points(xy), predicate="intersects")
        if not len(pi):
            return out
        pi, first = np.unique(pi, return_index=True)  # a point on a shared edge: either triangle
        ti = ti[first]
        v = self._tri.simplices[ti]
        a, b, c = (self.sounding_xy[v[:, k]] for k in range(3))
        p = xy[pi]
        det = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        l1 = ((b[:, 1] - c[:, 1]) * (p[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (p[:, 1] - c[:, 1])) / det
        l2 = ((c[:, 1] - a[:, 1]) * (p[:, 0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (p[:, 1] - c[:, 1])) / det
        z = self.sounding_depth[v]
        out[pi] = l1 * z[:, 0] + l2 * z[:, 1] + (1.0 - l1 - l2) * z[:, 2]
        return out

    @cached_property
    def keep_out(self) -> BaseGeometry:
        return shapely.union_all([z.geom for z in self.zones]) if self.zones else EMPTY

    def shallow(self, depth_m: float) -> BaseGeometry:
        """Where the known depth is less than `depth_m` (less a tolerance), as polygons."""
        key = round(float(depth_m), 3)
        if key in self._regions:
            return self._regions[key]
        region = EMPTY if key <= 0 or self._tri is None else _below(self._tri, self.sounding_depth, key - DEPTH_TOL_M)
        self._regions[key] = region
        return region

    def forbidden(self, depth_m: float) -> BaseGeometry:
        """Keep-out areas and water shallower than `depth_m`: what no path of such a vehicle enters."""
        sh = self.shallow(depth_m)
        if sh.is_empty:
            return self.keep_out
        return shapely.union(self.keep_out, sh) if self.zones else sh

    def hard(self, depth_m: float) -> BaseGeometry:
        """What a path may not cross at all: keep-out areas shrunk by half the contract's metre, and
        the shallow water itself."""
        parts = [z.geom.buffer(-KEEP_OUT_SHRINK_M / 2) for z in self.zones]
        sh = self.shallow(depth_m)
        if not sh.is_empty:
            parts.append(sh)
        return shapely.union_all(parts) if parts else EMPTY

    def graph(self, depth_m: float, margin_m: float) -> SeaGraph:
        """The sea graph of a vehicle needing `depth_m`, keeping `margin_m` where it can."""
        key = (round(float(depth_m), 3), round(float(margin_m), 3))
        g = self._graphs.get(key)
        if g is None:
            g = self._graphs[key] = SeaGraph(self.forbidden(depth_m), self.hard(depth_m), margin_m)
        return g

    # -- questions about places --------------------------------------------------------------
    def zone_at(self, xy: tuple[float, float]) -> Zone | None:
        """The keep-out area a point is inside (shrunk by the contract's metre), if any."""
        p = Point(xy)
        return next((z for z in self.zones if z.inner.contains(p)), None)

    def too_shallow(self, xy: tuple[float, float], depth_m: float) -> float | None:
        """The known depth at a point when it is shallower than `depth_m`, else None."""
        if depth_m <= 0:
            return None
        d = float(self.depth_at(np.array([xy]))[0])
        return d if math.isfinite(d) and d < depth_m - DEPTH_TOL_M else None

    def workable(self, area: BaseGeometry, depth_m: float) -> tuple[BaseGeometry, dict[str, float]]:
        """The part of a survey area a vehicle needing `depth_m` may work in, and what was cut
        (m² per reason: keep-out area ids, 'shallow'; 'unknown' is m² of unknown depth, kept)."""
        cut: dict[str, float] = {}
        rest = area
        for z in self.zones:
            if rest.intersects(z.geom):
                lost = rest.intersection(z.geom).area
                if lost > 0:
                    cut[z.id] = lost
                    rest = rest.difference(z.geom)
        sh = self.shallow(depth_m)
        if not sh.is_empty and rest.intersects(sh):
            lost = rest.intersection(sh).area
            if lost > 0:
                cut["shallow"] = lost
                rest = rest.difference(sh)
        if self.knows_depth and depth_m > 0:
            unknown = rest.difference(self.hull).area
            if unknown > 1.0:
                cut["unknown"] = unknown
        elif depth_m > 0 and not rest.is_empty and not self.knows_depth:
            cut["unknown"] = rest.area
        return rest, cut


def _below(tri, depth: np.ndarray, level: float) -> BaseGeometry:
    """The region where the linear interpolation over `tri` is below `level`."""
    simp = tri.simplices
    z = depth[simp]  # (T, 3)
    pts = tri.points[simp]  # (T, 3, 2)
    low = z < level
    n_low = low.sum(axis=1)
    pieces: list[np.ndarray] = []
    whole = n_low == 3
    pieces.extend(pts[whole])
    for k in (1, 2):
        sel = np.flatnonzero(n_low == k)
        if not sel.size:
            continue
        zz, pp, ll = z[sel], pts[sel], low[sel]
        # rotate each triangle so that vertex 0 is the odd one out (low when k == 1, high when 2)
        odd = np.argmax(ll if k == 1 else ~ll, axis=1)
        order = (odd[:, None] + np.arange(3)[None, :]) % 3
        rows = np.arange(len(sel))[:, None]
        zz, pp = zz[rows, order], pp[rows, order]
        t1 = ((level - zz[:, 0]) / (zz[:, 1] - zz[:, 0]))[:, None]
        t2 = ((level - zz[:, 0]) / (zz[:, 2] - zz[:, 0]))[:, None]
        a = pp[:, 0] + t1 * (pp[:, 1] - pp[:, 0])  # on edge 0-1
        b = pp[:, 0] + t2 * (pp[:, 2] - pp[:, 0])  # on edge 0-2
        if k == 1:  # the low corner and the two crossings
            pieces.extend(np.stack([pp[:, 0], a, b], axis=1))
        else:  # the two low corners and the crossings: a quadrilateral
            pieces.extend(np.stack([a, pp[:, 1], pp[:, 2], b], axis=1))
    if not pieces:
        return EMPTY
    polys = np.array([Polygon(p) for p in pieces], dtype=object)
    # slivers (the hull's edge has triangles of nearly collinear soundings, 100 m long and
    # millimetres wide) would vanish in the snapped union, yet the interpolation reads their
    # shallow depths: they are grown to SLIVER_M wide
    area, length = shapely.area(polys), shapely.length(polys)
    thin = 2.0 * area / np.maximum(length, 1e-12) < SLIVER_M
    if thin.any():
        polys[thin] = shapely.buffer(polys[thin], SLIVER_M / 2, quad_segs=1)
    polys = polys[shapely.area(polys) > 1e-9]
    if not len(polys):
        return EMPTY
    # the pieces tile the region (shared edges): a unary union, snapped to a millimetre grid so the
    # crossings two neighbours computed from opposite sides meet
    return shapely.make_valid(shapely.union_all(polys, grid_size=1e-3))
