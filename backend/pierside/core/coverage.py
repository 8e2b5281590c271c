"""Survey coverage: boustrophedon (lawnmower) paths over a polygon, in a local metric frame.

The contract's rule, checked from outside: the path as a LineString buffered by swath/2 with flat
caps, intersected with the polygon, covers at least 99 % of the polygon's area. Planning works in
a frame rotated so the sweep lines are horizontal ("a" along the lines, "b" across them):

1. Sweep direction: the polygon's minimum width (rotating calipers on the convex hull), lines
   parallel to that caliper edge, so the line count ceil(width / spacing) is smallest.
2. Cells: a boustrophedon cell decomposition. The polygon is cut into slabs at the b of every
   vertex where the boundary is not strictly monotone in b; inside a slab every horizontal line
   meets each piece in one interval, so no line crosses land. Slab pieces that connect one-to-one
   across a slab boundary are stacked into one cell; splits and merges (bays, islands, the arms
   of a U) start new cells.
3. Lines per cell: evenly spaced (spacing <= swath * (1 - overlap) <= swath); each line spans the
   extent along "a" of cell ∩ its band, so the flat-capped strip reaches the boundary even where
   an edge is slanted. That is the only place a path may leave the water, by at most half a band.
4. Cells are ordered greedily and their entry/exit variants chosen by dynamic programming; a
   connector is straight when it stays on the water, else a shortest path through the polygon's
   reflex vertices (visibility graph + Floyd-Warshall).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points
from shapely.validation import explain_validity

MAX_LINES = 20000
# Each line is stretched by this fraction of the swath past the polygon: cheap insurance that
# the flat caps still reach the boundary after the lon/lat round trip into another frame.
END_MARGIN_FRAC = 0.01
# Connectors may graze the boundary by this fraction of the swath ("inside, buffered a little").
ROUTE_TOL_FRAC = 0.001
# Beyond this many cells the greedy ordering is only restarted from the most promising states.
_GREEDY_ALL_STARTS = 25

XY = tuple[float, float]


@dataclass(frozen=True)
class CoveragePlan:
    """A lawnmower survey of one polygon, in the caller's metric frame.

    ``heading_deg`` is the sweep lines' axis, clockwise from north, in [0, 180) (lines are flown
    both ways). ``spacing_m`` is the widest spacing between adjacent lines actually used (lines
    are spread evenly, so it is at most swath * (1 - overlap)); for single-line plans it is that
    nominal spacing. ``coverage`` is the contract's rule evaluated on ``path``.
    """

    path: list[XY]
    length_m: float
    spacing_m: float
    heading_deg: float
    lines: int
    cells: int
    coverage: float

    def reversed(self) -> CoveragePlan:
        """The same survey flown from its exit to its entry."""
        return replace(self, path=list(reversed(self.path)))


# ----------------------------------------------------------------------------- public helpers


def coverage_fraction(path: Sequence[Sequence[float]], poly: Polygon, swath_m: float) -> float:
    """Fraction of ``poly``'s area inside ``path`` buffered by swath/2 with flat caps."""
    pts = _dedupe(np.asarray(path, dtype=float).reshape(-1, 2))
    if len(pts) < 2 or poly.area <= 0 or swath_m <= 0:
        return 0.0
    strip = shapely.buffer(LineString(pts), swath_m / 2.0, cap_style="flat")
    return float(shapely.intersection(strip, poly).area / poly.area)


def plan_coverage(
    poly: Polygon,
    swath_m: float,
    *,
    start_hint: tuple[float, float] | None = None,
    end_hint: tuple[float, float] | None = None,
    overlap: float = 0.1,
) -> CoveragePlan:
    """Plan a boustrophedon path covering ``poly`` with a payload of swath ``swath_m`` metres.

    The entry is chosen near ``start_hint`` and the exit near ``end_hint`` (both default to the
    polygon's centroid): among the entry/exit variants of the cells, the plan minimises
    dist(start_hint, entry) + path length + dist(exit, end_hint).
    """
    _validate_polygon(poly)
    swath = float(swath_m)
    if not math.isfinite(swath) or swath <= 0:
        raise ValueError(f"swath_m must be a positive number of metres, got {swath_m!r}")
    if not (0.0 <= overlap < 1.0):
        raise ValueError(f"overlap must be in [0, 1), got {overlap!r}")
    nominal = min(swath * (1.0 - overlap), swath)
    centroid = (poly.centroid.x, poly.centroid.y)
    start = _hint(start_hint, centroid, "start_hint")
    end = _hint(end_hint, centroid, "end_hint")

    u, v, width = _min_width_axes(poly)
    expected = 1 if width <= swath else math.ceil(width / nominal - 1e-9)
    if expected > MAX_LINES:
        raise ValueError(f"area too large for the swath: {expected} lines")

    rot = shapely.affinity.affine_transform(poly, [u[0], u[1], v[0], v[1], 0.0, 0.0])
    tol = _tolerance(rot)
    margin = END_MARGIN_FRAC * swath
    # Narrower than a swath: one line along the long axis covers it all, whatever its shape.
    cell_geoms = [rot] if width <= swath else _decompose(rot, tol)

    cells: list[_Cell] = []
    for g in cell_geoms:
        lines, spacing = _cell_lines(g, nominal, swath, margin)
        if len(lines):
            cells.append(_Cell(lines, spacing))
    total = sum(len(c.lines) for c in cells)
    if total > MAX_LINES:
        raise ValueError(f"area too large for the swath: {total} lines")
    if not cells:
        raise ValueError("polygon produced no sweep lines (degenerate geometry?)")

    s_ab, e_ab = _to_ab(np.array([start, end]), u, v)
    router = _Router(rot, tol + ROUTE_TOL_FRAC * swath, swath / 2.0 + margin + ROUTE_TOL_FRAC * swath)
    path_ab = _tour(cells, router, s_ab, e_ab)
    pts = _dedupe(_to_xy(path_ab, u, v), tol)
    if len(pts) < 2:
        raise ValueError("polygon produced a degenerate path")
    path = [(float(x), float(y)) for x, y in pts]
    multi = [c.spacing for c in cells if len(c.lines) > 1]
    return CoveragePlan(
        path=path,
        length_m=_length(pts),
        spacing_m=max(multi) if multi else nominal,
        heading_deg=math.degrees(math.atan2(u[0], u[1])) % 180.0,
        lines=total,
        cells=len(cells),
        coverage=coverage_fraction(pts, poly, swath),
    )


def split_area(poly: Polygon, parts: int) -> list[Polygon]:
    """Split ``poly`` into ``parts`` connected pieces of equal area by parallel cuts.

    Cut direction: parallel to the polygon's own sweep lines (offsets along the sweep advance).
    Each piece then keeps full-length lines and the same heading, so equal area means about equal
    line-km and an equal share of the turns; cutting across the lines instead would give every
    piece a turn per line of the whole area, and stubby pieces whose best heading flips. If those
    cuts leave a piece in several parts (e.g. across the arms of a U), cuts across the lines are
    tried; if both fail, ValueError.
    """
    _validate_polygon(poly)
    if isinstance(parts, bool) or not isinstance(parts, int) or parts < 1:
        raise ValueError(f"parts must be a positive integer, got {parts!r}")
    if parts == 1:
        return [poly]
    u, v, _ = _min_width_axes(poly)
    for normal in (v, u):
        pieces = _equal_slices(poly, normal, parts)
        if pieces is not None:
            return pieces
    raise ValueError(f"cannot split this polygon into {parts} connected parts by parallel cuts")


# ----------------------------------------------------------------------------- validation


def _validate_polygon(poly: object) -> None:
    if not isinstance(poly, Polygon):
        raise ValueError(f"expected a shapely Polygon, got {type(poly).__name__}")
    if poly.is_empty or not poly.is_valid:
        raise ValueError(f"polygon is not valid: {explain_validity(poly)}")
    if not poly.area > 0:
        raise ValueError("polygon has no area")


def _hint(h: Sequence[float] | None, default: XY, name: str) -> XY:
    if h is None:
        return default
    if len(h) != 2 or not all(math.isfinite(float(c)) for c in h):
        raise ValueError(f"{name} must be a finite (x, y) pair, got {h!r}")
    return (float(h[0]), float(h[1]))


# ----------------------------------------------------------------------------- geometry helpers


def _min_width_axes(poly: Polygon) -> tuple[np.ndarray, np.ndarray, float]:
    """(u, v, width): u along the sweep lines (a hull edge of minimum width), v = u turned +90°.

    u is signed so the heading atan2(ux, uy) falls in [0, 180).
    """
    pts = np.asarray(poly.convex_hull.exterior.coords)[:-1]
    edges = np.roll(pts, -1, axis=0) - pts
    lens = np.hypot(edges[:, 0], edges[:, 1])
    dirs = edges[lens > 0] / lens[lens > 0, None]
    normals = np.column_stack([-dirs[:, 1], dirs[:, 0]])
    best_w, best_i = math.inf, 0
    for k in range(0, len(normals), 1024):  # chunked so huge hulls stay O(n) in memory
        proj = pts @ normals[k : k + 1024].T
        widths = proj.max(axis=0) - proj.min(axis=0)
        i = int(np.argmin(widths))
        if widths[i] < best_w - 1e-9 * max(1.0, best_w if math.isfinite(best_w) else 1.0):
            best_w, best_i = float(widths[i]), k + i
    u = dirs[best_i]
    if u[0] < 0 or (u[0] == 0 and u[1] < 0):
        u = -u
    return u, np.array([-u[1], u[0]]), best_w


def _to_ab(pts: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.column_stack([pts @ u, pts @ v])


def _to_xy(pts: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return pts[:, :1] * u + pts[:, 1:2] * v


def _tolerance(g: BaseGeometry) -> float:
    """Snapping distance for coordinate comparisons, relative to the coordinates' magnitude."""
    x0, y0, x1, y1 = g.bounds
    return max(1e-9 * max(abs(x0), abs(y0), abs(x1), abs(y1), x1 - x0, y1 - y0), 1e-9)


def _dedupe(pts: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    if len(pts) < 2:
        return pts
    step = np.hypot(*np.diff(pts, axis=0).T)
    return pts[np.concatenate([[True], step > tol])]


def _length(pts: np.ndarray) -> float:
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def _segments(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return shapely.linestrings(np.stack([p, q], axis=1))


# ----------------------------------------------------------------------------- splitting


def _equal_slices(poly: Polygon, normal: np.ndarray, parts: int) -> list[Polygon] | None:
    """Cut ``poly`` by lines perpendicular to ``normal`` into ``parts`` equal areas.

    Cut offsets are found together by bisection (the area below an offset is monotone in it).
    The slabs are built in the caller's frame so the pieces share the original's coordinates.
    None when a piece falls apart into several polygons.
    """
    tangent = np.array([-normal[1], normal[0]])
    xy = np.asarray(poly.exterior.coords)
    t_lo, t_hi = float((xy @ normal).min()), float((xy @ normal).max())
    w_lo, w_hi = float((xy @ tangent).min()) - 1.0, float((xy @ tangent).max()) + 1.0

    def slabs(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        corners = [(lo, w_lo), (hi, w_lo), (hi, w_hi), (lo, w_hi)]
        ring = np.stack(
            [t[:, None] * normal + np.full_like(t, w)[:, None] * tangent for t, w in corners], axis=1
        )
        return shapely.polygons(ring)

    area = poly.area
    target = area * np.arange(1, parts) / parts
    lo, hi = np.full(parts - 1, t_lo), np.full(parts - 1, t_hi)
    floor = np.full(parts - 1, t_lo - 1.0)
    for _ in range(200):
        if (hi - lo).max() <= 1e-9 * max(1.0, t_hi - t_lo):
            break
        mid = (lo + hi) / 2
        below = shapely.area(shapely.intersection(poly, slabs(floor, mid)))
        small = below < target
        lo, hi = np.where(small, mid, lo), np.where(small, hi, mid)
    cuts = np.concatenate([[t_lo - 1.0], (lo + hi) / 2, [t_hi + 1.0]])
    pieces = shapely.intersection(poly, slabs(cuts[:-1], cuts[1:]))
    out = []
    for g in pieces:
        polys = [p for p in shapely.get_parts(g) if isinstance(p, Polygon) and p.area > 1e-9 * area]
        if len(polys) != 1 or not polys[0].is_valid:
            return None
        out.append(polys[0])
    return out


# ----------------------------------------------------------------------------- cell decomposition


def _decompose(rot: Polygon, tol: float) -> list[BaseGeometry]:
    """Boustrophedon cells of ``rot`` (sweep lines horizontal), bottom to top by first slab."""
    cuts = _event_levels(rot, tol)
    a0, _, a1, _ = rot.bounds
    lo, hi = cuts[:-1].copy(), cuts[1:].copy()
    lo[0] -= 1.0  # the outer slabs reach past the polygon: no vertex falls outside by round-off
    hi[-1] += 1.0
    pieces, slab = shapely.get_parts(
        shapely.intersection(rot, shapely.box(a0 - 1, lo, a1 + 1, hi)), return_index=True
    )
    keep = (shapely.get_type_id(pieces) == 3) & (shapely.area(pieces) > tol * tol)
    pieces, slab = pieces[keep], slab[keep]
    up: dict[int, set[int]] = defaultdict(set)
    down: dict[int, set[int]] = defaultdict(set)
    for a, b in _touching(pieces, slab, cuts, tol):
        up[a].add(b)
        down[b].add(a)
    # A piece continues the cell below only when the two see each other and nothing else.
    cell_of: list[int] = []
    groups: list[list[int]] = []
    for i in range(len(pieces)):
        below = down.get(i, set())
        if len(below) == 1:
            (a,) = below
            if len(up[a]) == 1:
                cell_of.append(cell_of[a])
                groups[cell_of[a]].append(i)
                continue
        cell_of.append(len(groups))
        groups.append([i])
    return [pieces[g[0]] if len(g) == 1 else shapely.union_all(pieces[g]) for g in groups]


def _event_levels(rot: Polygon, tol: float) -> np.ndarray:
    """Sorted b-levels of vertices where the boundary is not strictly monotone in b.

    Between two consecutive levels all boundary chains run monotonically from bottom to top, so
    each piece of a slab meets every horizontal line in a single interval. Extra levels (e.g. on
    horizontal edges) are harmless: pieces joined one-to-one merge back into one cell.
    """
    levels = []
    for ring in [rot.exterior, *rot.interiors]:
        b = np.asarray(ring.coords)[:-1, 1]
        prev, nxt = np.roll(b, 1), np.roll(b, -1)
        through = ((prev < b) & (b < nxt)) | ((prev > b) & (b > nxt))
        levels.append(b[~through])
    lv = np.unique(np.concatenate(levels))
    keep = np.concatenate([[True], np.diff(lv) > tol])
    lv = lv[keep]
    if len(lv) < 2:  # cannot happen for a polygon with area, but never build an empty slab list
        _, b0, _, b1 = rot.bounds
        lv = np.array([b0, b1])
    return lv


def _touching(pieces: np.ndarray, slab: np.ndarray, cuts: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """Pairs (lower, upper) of pieces in adjacent slabs sharing a stretch of their common cut.

    Uses the pieces' horizontal edges lying on the cut, not a geometric intersection, so shared
    edges computed separately by two clips still match, and touching at a single vertex (a pinch)
    does not count as connected.
    """
    rings, ring_piece = shapely.get_rings(pieces, return_index=True)
    xy, ring_of = shapely.get_coordinates(rings, return_index=True)
    same = ring_of[:-1] == ring_of[1:]
    p0, p1 = xy[:-1][same], xy[1:][same]
    piece = ring_piece[ring_of[:-1][same]]
    s = slab[piece]
    horizontal = np.abs(p0[:, 1] - p1[:, 1]) <= tol
    lo_a, hi_a = np.minimum(p0[:, 0], p1[:, 0]), np.maximum(p0[:, 0], p1[:, 0])
    on_top = (
        horizontal
        & (np.abs(p0[:, 1] - cuts[np.minimum(s + 1, len(cuts) - 1)]) <= tol)
        & (s + 1 < len(cuts) - 1)
    )
    on_bottom = horizontal & (np.abs(p0[:, 1] - cuts[s]) <= tol) & (s > 0)
    tops: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    bottoms: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    for i in np.flatnonzero(on_top):
        tops[int(s[i]) + 1].append((int(piece[i]), lo_a[i], hi_a[i]))
    for i in np.flatnonzero(on_bottom):
        bottoms[int(s[i])].append((int(piece[i]), lo_a[i], hi_a[i]))
    shared: dict[tuple[int, int], float] = defaultdict(float)
    for cut, below in tops.items():
        for pa, la, ha in below:
            for pb, lb, hb in bottoms.get(cut, ()):
                shared[(pa, pb)] += max(0.0, min(ha, hb) - max(la, lb))
    return [pair for pair, length in shared.items() if length > 10 * tol]


# ----------------------------------------------------------------------------- lines in a cell


@dataclass(frozen=True)
class _Cell:
    lines: np.ndarray  # (m, 3): a_lo, a_hi, b, ordered by b
    spacing: float

    def variants(self) -> list[np.ndarray]:
        """The four ways to fly the cell: bottom-up or top-down, first line left- or right-first."""
        out = []
        for lines in (self.lines, self.lines[::-1]):
            k = np.arange(len(lines))
            for left_first in (True, False):
                lr = (k % 2 == 0) == left_first
                pts = np.empty((2 * len(lines), 2))
                pts[0::2, 0] = np.where(lr, lines[:, 0], lines[:, 1])
                pts[1::2, 0] = np.where(lr, lines[:, 1], lines[:, 0])
                pts[:, 1] = np.repeat(lines[:, 2], 2)
                out.append(pts)
        return out


def _cell_lines(cell: BaseGeometry, nominal: float, swath: float, margin: float) -> tuple[np.ndarray, float]:
    """Sweep lines of one monotone cell and the spacing used.

    Lines are spread evenly over the cell's height (spacing <= nominal); line k serves the band
    of width `spacing` around it and spans that band's extent of the cell, so its swath rectangle
    contains the whole band even under slanted edges.
    """
    a0, b0, a1, b1 = cell.bounds
    h = b1 - b0
    n = 1 if h <= swath else math.ceil(h / nominal - 1e-9)
    spacing = h / n
    edges = b0 + spacing * np.arange(n + 1)
    edges[0], edges[-1] = b0 - 1.0, b1 + 1.0
    centres = b0 + spacing * (np.arange(n) + 0.5)
    bands = shapely.intersection(cell, shapely.box(a0 - 1, edges[:-1], a1 + 1, edges[1:]))
    bounds = shapely.bounds(bands)
    ok = ~np.isnan(bounds[:, 0]) & (bounds[:, 2] > bounds[:, 0])
    lines = np.column_stack([bounds[ok, 0] - margin, bounds[ok, 2] + margin, centres[ok]])
    return lines, spacing


# ----------------------------------------------------------------------------- connectors


class _Router:
    """Shortest connectors between points near the polygon, not crossing land.

    A leg is allowed when it stays within ``reach`` of the water and meets the water (grown by
    ``tol``) in a single stretch: it may start or end off the water (line ends overshoot a
    slanted shore by up to half a band) but never crosses land in its middle. Longer routes bend
    at the polygon's reflex vertices (shortest paths in a polygon only bend there).
    """

    def __init__(self, rot: Polygon, tol: float, reach: float) -> None:
        self.rot = rot
        self.water = rot.buffer(tol)
        self.near = rot.buffer(reach)
        shapely.prepare(self.water)
        shapely.prepare(self.near)
        self._graph: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def legal(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Vectorised leg test for segment arrays p[i] -> q[i]."""
        ok = np.ones(len(p), dtype=bool)
        real = np.hypot(*(q - p).T) > 0
        if not real.any():
            return ok
        segs = _segments(p[real], q[real])
        good = shapely.covers(self.near, segs)
        unsure = good & ~shapely.covers(self.water, segs)
        if unsure.any():
            wet = shapely.intersection(segs[unsure], self.water)
            good[unsure] = (shapely.get_type_id(wet) == 1) & ~shapely.is_empty(wet)
        ok[real] = good
        return ok

    def graph(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(nodes, all-pairs distances, next hop) over the reflex vertices."""
        if self._graph is None:
            nodes = _reflex_vertices(self.rot)
            r = len(nodes)
            dist = np.full((r, r), np.inf)
            np.fill_diagonal(dist, 0.0)
            if r > 1:
                i, j = np.triu_indices(r, 1)
                vis = shapely.covers(self.water, _segments(nodes[i], nodes[j]))
                d = np.hypot(*(nodes[j[vis]] - nodes[i[vis]]).T)
                dist[i[vis], j[vis]] = d
                dist[j[vis], i[vis]] = d
            hop = np.where(np.isfinite(dist), np.arange(r)[None, :], -1)
            for k in range(r):  # Floyd-Warshall, one vectorised relaxation per pivot
                alt = dist[:, k, None] + dist[None, k, :]
                better = alt < dist
                dist = np.where(better, alt, dist)
                hop = np.where(better, hop[:, k, None], hop)
            self._graph = (nodes, dist, hop)
        return self._graph

    def plan(self, pts: np.ndarray) -> tuple[np.ndarray, Callable[[int, int], list[np.ndarray]]]:
        """Connector lengths between all pairs of ``pts`` and a function giving the route p -> q."""
        n = len(pts)
        i, j = np.triu_indices(n, 1)
        direct = np.full((n, n), np.inf)
        vis = self.legal(pts[i], pts[j])
        direct[i[vis], j[vis]] = np.hypot(*(pts[j[vis]] - pts[i[vis]]).T)
        direct = np.minimum(direct, direct.T)
        np.fill_diagonal(direct, 0.0)
        if np.isfinite(direct).all():
            return direct, lambda a, b: [pts[a], pts[b]]
        nodes, dist, hop = self.graph()
        r = len(nodes)
        proxy, offset = pts.copy(), np.zeros(n)
        leg = np.full((n, r), np.inf)
        via = np.full((n, n), np.inf)
        if r:
            seen = self.legal(np.repeat(pts, r, axis=0), np.tile(nodes, (n, 1))).reshape(n, r)
            # A point that sees neither a node nor another point steps onto the shore first.
            for p in np.flatnonzero(~seen.any(axis=1) & (np.isfinite(direct).sum(axis=1) == 1)):
                proxy[p] = nearest_points(self.rot.boundary, Point(pts[p]))[0].coords[0]
                offset[p] = float(np.hypot(*(proxy[p] - pts[p])))
                seen[p] = self.legal(np.repeat(proxy[p : p + 1], r, axis=0), nodes)
            span = np.hypot(proxy[:, None, 0] - nodes[None, :, 0], proxy[:, None, 1] - nodes[None, :, 1])
            leg = np.where(seen, span + offset[:, None], np.inf)
            for p in range(n):
                to_node = (leg[p][:, None] + dist).min(axis=0)  # p -> ... -> node v
                via[p] = (to_node[None, :] + leg).min(axis=1)  # ... -> v -> q
        total = np.minimum(direct, via)

        def route(a: int, b: int) -> list[np.ndarray]:
            if direct[a, b] <= via[a, b] or not np.isfinite(via[a, b]):
                return [pts[a], pts[b]]  # straight, also the last resort if no route exists
            cost = leg[a][:, None] + dist + leg[b][None, :]
            s, t = (int(x) for x in np.unravel_index(int(np.argmin(cost)), cost.shape))
            hops = [s]
            while hops[-1] != t:
                hops.append(int(hop[hops[-1], t]))
            out = [pts[a]] + ([proxy[a]] if offset[a] else []) + [nodes[h] for h in hops]
            return out + ([proxy[b]] if offset[b] else []) + [pts[b]]

        return total, route


def _reflex_vertices(rot: Polygon) -> np.ndarray:
    """Vertices where the water turns clockwise (exterior CCW, holes CW): corners of land."""
    g = orient(rot, sign=1.0)
    out = []
    for ring in [g.exterior, *g.interiors]:
        c = np.asarray(ring.coords)[:-1]
        d0, d1 = c - np.roll(c, 1, axis=0), np.roll(c, -1, axis=0) - c
        cross = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
        scale = np.hypot(*d0.T) * np.hypot(*d1.T)
        out.append(c[cross < -1e-12 * scale])
    return np.concatenate(out) if out else np.zeros((0, 2))


# ----------------------------------------------------------------------------- touring the cells


@dataclass(frozen=True)
class _Costs:
    """Tour costs over states k = 4 * cell + variant."""

    first: np.ndarray  # dist(start_hint, entry of k)
    own: np.ndarray  # length flown inside state k
    last: np.ndarray  # dist(exit of k, end_hint)
    trans: np.ndarray  # connector from the exit of state i to the entry of state j

    def total(self, states: list[int]) -> float:
        cost = self.first[states[0]] + self.own[states].sum() + self.last[states[-1]]
        return float(cost + sum(self.trans[a, b] for a, b in zip(states, states[1:], strict=False)))


def _tour(cells: list[_Cell], router: _Router, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Order cells and pick each one's variant; return the whole path in the rotated frame."""
    flat = [p for c in cells for p in c.variants()]
    entry = np.array([p[0] for p in flat])
    exit_ = np.array([p[-1] for p in flat])
    own = np.array([_length(p) for p in flat])
    first = np.hypot(*(entry - start).T)
    last = np.hypot(*(exit_ - end).T)
    if len(cells) == 1:
        return flat[int(np.argmin(first + own + last))]
    # Every entry/exit is one of a cell's four corners: route between distinct corners only.
    k = len(flat)
    corners, corner_of = np.unique(np.concatenate([entry, exit_]), axis=0, return_inverse=True)
    corner_of = corner_of.ravel()
    dist, route = router.plan(corners)
    costs = _Costs(first, own, last, dist[np.ix_(corner_of[k:], corner_of[:k])])
    states = min((_best_variants(o, costs) for o in _greedy_orders(len(cells), costs)), key=costs.total)
    parts = [flat[states[0]]]
    for a, b in zip(states, states[1:], strict=False):
        parts.append(np.array(route(int(corner_of[k + a]), int(corner_of[b]))[1:-1]).reshape(-1, 2))
        parts.append(flat[b])
    return np.concatenate(parts)


def _greedy_orders(n: int, c: _Costs) -> list[list[int]]:
    """Nearest-next cell orders, one per promising first state (all of them for few cells)."""
    cell = np.arange(4 * n) // 4
    starts = np.argsort(c.first + c.own)
    if n > _GREEDY_ALL_STARTS:
        starts = starts[:16]
    orders = []
    for s in starts:
        cur, seen = int(s), np.zeros(n, dtype=bool)
        seen[cell[cur]] = True
        order = [int(cell[cur])]
        for _ in range(n - 1):
            step = c.trans[cur] + c.own
            step[seen[cell]] = np.inf
            cur = int(np.argmin(step))
            seen[cell[cur]] = True
            order.append(int(cell[cur]))
        orders.append(order)
    return orders


def _best_variants(order: list[int], c: _Costs) -> list[int]:
    """For a fixed cell order, the variant of each cell minimising the whole tour (Viterbi)."""
    states = [np.arange(4 * i, 4 * i + 4) for i in order]
    acc = c.first[states[0]] + c.own[states[0]]
    back = []
    for prev, cur in zip(states, states[1:], strict=False):
        step = acc[:, None] + c.trans[np.ix_(prev, cur)] + c.own[cur][None, :]
        back.append(np.argmin(step, axis=0))
        acc = step.min(axis=0)
    v = int(np.argmin(acc + c.last[states[-1]]))
    picks = [v]
    for b in reversed(back):
        v = int(b[v])
        picks.append(v)
    picks.reverse()
    return [int(st[v]) for st, v in zip(states, picks, strict=True)]
