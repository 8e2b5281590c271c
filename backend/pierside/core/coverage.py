"""Survey coverage: boustrophedon (lawnmower) paths over a polygon, in a local metric frame.

The contract's rule, checked from outside: the path as a LineString buffered by swath/2 with flat
caps, intersected with the polygon, covers at least 99 % of the polygon's area. Planning works in
a frame rotated so the sweep lines are horizontal ("a" along the lines, "b" across them):

1. Sweep direction: the polygon's minimum width (rotating calipers on the convex hull), lines
   parallel to that caliper edge, so the line count ceil(width / spacing) is smallest.
2. Cells: a boustrophedon cell decomposition. The polygon is cut into slabs at the b of every
   vertex where the boundary is not strictly monotone in b; inside a slab every horizontal line
   meets each piece in one interval. Pieces are stacked into a cell across a cut when they are
   each other's widest link and any other branch there is narrower than a line spacing; real
   splits and merges (islands, the arms of a U, a pier) start new cells. Every line of a cell
   therefore meets the cell in one stretch of water.
3. Lines per cell: evenly spaced (spacing <= swath * (1 - overlap) <= swath); each line spans the
   extent along "a" of cell ∩ its band, so the flat-capped strip reaches the boundary even where
   an edge is slanted. That is the one place a path leaves the water: line ends overshoot a
   slanted shore by at most half a band (and may clip the tip of a sharp spit that way). Where a
   cell's width jumps by a spacing or more (a shore parallel to the lines lies on a cut), band
   boundaries are put on that cut so no line overshoots across the step.
4. Cells are ordered greedily (restarted from many first cells) and each cell's entry/exit
   variant is chosen by dynamic programming, on connector lengths estimated over a graph of the
   cells' corners. The connectors flown are straight when legal (no stretch over land between
   two stretches of water), else shortest paths through the polygon's reflex vertices
   (visibility graph + Floyd-Warshall).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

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
# Routes get on and off the reflex-vertex graph at the nearest few vertices first.
_NEAR_CORNERS = 32

XY = tuple[float, float]


@dataclass(frozen=True)
class CoveragePlan:
    """A lawnmower survey of one polygon, in the caller's metric frame.

    ``heading_deg`` is the sweep lines' axis, clockwise from north, in [0, 180) (lines are flown
    both ways). ``spacing_m`` is the widest spacing between adjacent lines actually used (lines
    are spread evenly, so it is at most swath * (1 - overlap)); for single-line plans it is that
    nominal spacing. ``coverage`` is the contract's rule evaluated on ``path``, when asked (a
    buffer and an intersection: a fifth of the plan's time, and planning never asks).
    """

    path: list[XY]
    length_m: float
    spacing_m: float
    heading_deg: float
    lines: int
    cells: int
    poly: Polygon = field(repr=False, compare=False)
    swath_m: float = field(repr=False, compare=False)

    @cached_property
    def coverage(self) -> float:
        return coverage_fraction(self.path, self.poly, self.swath_m)

    def reversed(self) -> CoveragePlan:
        """The same survey flown from its exit to its entry."""
        return replace(self, path=list(reversed(self.path)))


# ----------------------------------------------------------------------------- public API



# a ring's vertices shifted by one (np.roll, without its generality: it costs ~20 us a call, and
# compiling a 500-survey mission makes ~1,500 of them)
def _prev(a: np.ndarray) -> np.ndarray:
    return np.concatenate((a[-1:], a[:-1]))


def _next(a: np.ndarray) -> np.ndarray:
    return np.concatenate((a[1:], a[:1]))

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
    polygon's centroid): among the cells' entry/exit variants the plan minimises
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
    parts = _Cells([rot], [[]], set()) if width <= swath else _decompose(rot, tol, nominal)
    cell_lines, adjacent = _lay_lines(parts, nominal, swath, margin)
    total = sum(len(lines) for lines, _ in cell_lines)
    if total > MAX_LINES:
        raise ValueError(f"area too large for the swath: {total} lines")
    if not cell_lines:
        raise ValueError("polygon produced no sweep lines (degenerate geometry?)")

    router = _Router(rot, tol + ROUTE_TOL_FRAC * swath, swath / 2.0 + margin + ROUTE_TOL_FRAC * swath)
    cells = [_variants(lines, router) for lines, _ in cell_lines]
    s_ab, e_ab = _to_ab(np.array([start, end]), u, v)
    pts = _dedupe(_to_xy(_tour(cells, adjacent, router, s_ab, e_ab), u, v), tol)
    if len(pts) < 2:
        raise ValueError("polygon produced a degenerate path")
    used = [s for lines, s in cell_lines if s > 0]
    return CoveragePlan(
        path=[(float(x), float(y)) for x, y in pts],
        length_m=_length(pts),
        spacing_m=max(used) if used else nominal,
        heading_deg=math.degrees(math.atan2(u[0], u[1])) % 180.0,
        lines=total,
        cells=len(cells),
        poly=poly,
        swath_m=swath,
    )


def split_area(poly: Polygon, parts: int) -> list[Polygon]:
    """Split ``poly`` into ``parts`` connected pieces of equal area by parallel cuts.

    Cut direction: parallel to the polygon's own sweep lines (offsets along the sweep advance).
    Each piece then keeps full-length lines and the same heading, so equal area means about equal
    line-km and an equal share of the turns, i.e. about equal survey time. Cutting across the
    lines instead would give every piece one turn per line of the whole area, and stubby pieces
    whose best heading flips. If those cuts leave a piece in several parts (e.g. across the arms
    of a U), cuts across the lines are tried; if both fail, ValueError.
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
    edges = _next(pts) - pts
    lens = np.hypot(edges[:, 0], edges[:, 1])
    dirs = edges[lens > 0] / lens[lens > 0, None]
    normals = np.column_stack([-dirs[:, 1], dirs[:, 0]])
    widths = np.empty(len(normals))
    for k in range(0, len(normals), 1024):  # chunked so huge hulls stay bounded in memory
        proj = pts @ normals[k : k + 1024].T
        widths[k : k + 1024] = proj.max(axis=0) - proj.min(axis=0)
    best = int(np.argmin(widths))
    u = dirs[best]
    if u[0] < 0 or (u[0] == 0 and u[1] < 0):
        u = -u
    return u, np.array([-u[1], u[0]]), float(widths[best])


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


def _polygonal_bounds(geoms: np.ndarray) -> np.ndarray:
    """Bounds of each geometry's polygonal parts (clips also return touching lines and points)."""
    parts, idx = shapely.get_parts(geoms, return_index=True)
    keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > 0)
    out = np.full((len(geoms), 4), np.nan)
    b = shapely.bounds(parts[keep])
    for col, fn in ((0, np.fmin), (1, np.fmin), (2, np.fmax), (3, np.fmax)):
        fn.at(out[:, col], idx[keep], b[:, col])
    return out


# ----------------------------------------------------------------------------- splitting


def _equal_slices(poly: Polygon, normal: np.ndarray, parts: int) -> list[Polygon] | None:
    """Cut ``poly`` by lines perpendicular to ``normal`` into ``parts`` equal areas.

    All cut offsets are bisected together (the area below an offset is monotone in it). Slabs
    are built in the caller's frame so the pieces keep the original's coordinates. None when a
    piece falls apart into several polygons.
    """
    tangent = np.array([-normal[1], normal[0]])
    xy = np.asarray(poly.exterior.coords)
    t_lo, t_hi = float((xy @ normal).min()), float((xy @ normal).max())
    w_lo, w_hi = float((xy @ tangent).min()) - 1.0, float((xy @ tangent).max()) + 1.0

    def slabs(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        corners = [(lo, w_lo), (hi, w_lo), (hi, w_hi), (lo, w_hi)]
        ring = np.stack([t[:, None] * normal + w * tangent for t, w in corners], axis=1)
        return shapely.polygons(ring)

    area = poly.area
    target = area * np.arange(1, parts) / parts
    lo, hi = np.full(parts - 1, t_lo), np.full(parts - 1, t_hi)
    floor = np.full(parts - 1, t_lo - 1.0)
    while (hi - lo).max() > 1e-9 * max(1.0, t_hi - t_lo):
        mid = (lo + hi) / 2
        small = shapely.area(shapely.intersection(poly, slabs(floor, mid))) < target
        lo, hi = np.where(small, mid, lo), np.where(small, hi, mid)
    cuts = np.concatenate([[t_lo - 1.0], (lo + hi) / 2, [t_hi + 1.0]])
    out = []
    for g in shapely.intersection(poly, slabs(cuts[:-1], cuts[1:])):
        polys = [p for p in shapely.get_parts(g) if isinstance(p, Polygon) and p.area > 1e-9 * area]
        if len(polys) != 1 or not polys[0].is_valid:
            return None
        out.append(polys[0])
    return out


# ----------------------------------------------------------------------------- cell decomposition


@dataclass(frozen=True)
class _Cells:
    """A decomposition: per cell its geometry and width-step levels; adjacent cell pairs."""

    geoms: list[BaseGeometry]
    steps: list[list[float]]
    adjacent: set[tuple[int, int]]


def _decompose(rot: Polygon, tol: float, minor: float) -> _Cells:
    """Boustrophedon cells of ``rot`` (sweep lines horizontal), stacked from slab pieces.

    A piece continues the cell below when the two are each other's widest link across the cut
    and every other link of either is narrower than ``minor`` (a pocket off a rough shore): the
    stack stays monotone, and the pocket gets its own cell instead of chopping the main body.
    A step level is a cut inside a cell where its width jumps by at least ``minor`` (part of
    the cut is shore): lines are laid out so that no band straddles it.
    """
    cuts = _event_levels(rot, tol)
    rot = _snap_levels(rot, cuts, tol)
    a0, _, a1, _ = rot.bounds
    lo, hi = cuts[:-1].copy(), cuts[1:].copy()
    lo[0] -= 1.0  # the outer slabs reach past the polygon: no vertex falls outside by round-off
    hi[-1] += 1.0
    clips = shapely.intersection(rot, shapely.box(a0 - 1, lo, a1 + 1, hi))
    pieces, slab = shapely.get_parts(clips, return_index=True)
    keep = (shapely.get_type_id(pieces) == 3) & (shapely.area(pieces) > tol * tol)
    pieces, slab = pieces[keep], slab[keep]
    shared, jumps = _touching(pieces, slab, cuts, tol)
    up: dict[int, dict[int, float]] = defaultdict(dict)
    down: dict[int, dict[int, float]] = defaultdict(dict)
    for (a, b), w in shared.items():
        up[a][b] = w
        down[b][a] = w

    def main_branch(links: dict[int, float]) -> int:
        best = max(links, key=links.__getitem__)
        return best if all(w < minor for k, w in links.items() if k != best) else -1

    cell_of: list[int] = []
    groups: list[list[int]] = []
    levels: list[list[float]] = []
    for i in range(len(pieces)):  # get_parts keeps slab order, so pieces go bottom to top
        a = main_branch(down[i]) if down.get(i) else -1
        if a >= 0 and main_branch(up[a]) == i:
            cell_of.append(cell_of[a])
            groups[cell_of[a]].append(i)
            if jumps[(a, i)] >= minor:
                levels[cell_of[a]].append(float(cuts[slab[i]]))
            continue
        cell_of.append(len(groups))
        groups.append([i])
        levels.append([])
    geoms = [pieces[g[0]] if len(g) == 1 else shapely.union_all(pieces[g]) for g in groups]
    pairs = ((cell_of[a], cell_of[b]) for a, b in shared)
    adjacent = {(min(x, y), max(x, y)) for x, y in pairs if x != y}
    return _Cells(geoms, levels, adjacent)


def _event_levels(rot: Polygon, tol: float) -> np.ndarray:
    """Sorted b-levels of vertices where the boundary is not strictly monotone in b.

    Between two consecutive levels all boundary chains run monotonically from bottom to top, so
    each piece of a slab meets every horizontal line in a single interval. Extra levels (e.g. on
    horizontal edges) are harmless: pieces joined one-to-one merge back into one cell.
    """
    levels = []
    for ring in [rot.exterior, *rot.interiors]:
        b = np.asarray(ring.coords)[:-1, 1]
        prev, nxt = _prev(b), _next(b)
        through = ((prev < b) & (b < nxt)) | ((prev > b) & (b > nxt))
        levels.append(b[~through])
    # np.sort, not np.unique: the line below drops repeats anyway, and np.unique imports numpy.ma
    # on its first call (45-190 ms, once per planning process)
    lv = np.sort(np.concatenate(levels))
    return lv[np.concatenate([[True], np.diff(lv) > tol])]


def _snap_levels(rot: Polygon, cuts: np.ndarray, tol: float) -> Polygon:
    """Put vertices within ``tol`` of a cut exactly on it.

    After rotation two "level" vertices often differ by an ulp; left 1e-14 above the cut, one
    would tie two pieces of a slab together through a sliver and break monotonicity.
    """

    def snap(xy: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(cuts, xy[:, 1]), 1, len(cuts) - 1)
        near = np.where(xy[:, 1] - cuts[i - 1] < cuts[i] - xy[:, 1], cuts[i - 1], cuts[i])
        out = xy.copy()
        hit = np.abs(xy[:, 1] - near) <= tol
        out[hit, 1] = near[hit]
        return out

    snapped = shapely.transform(rot, snap)
    return snapped if snapped.is_valid else rot


def _touching(
    pieces: np.ndarray, slab: np.ndarray, cuts: np.ndarray, tol: float
) -> tuple[dict[tuple[int, int], float], dict[tuple[int, int], float]]:
    """Links (lower, upper) -> shared length, between pieces of adjacent slabs sharing a stretch
    of their cut; and per link its width jump: how much of either piece's edge on the cut is
    shore rather than shared.

    Uses the pieces' edges lying on the cut rather than a geometric intersection, so shared edges
    clipped separately still match, and meeting at a single vertex (a pinch) is no link.
    """
    rings, ring_piece = shapely.get_rings(pieces, return_index=True)
    xy, ring_of = shapely.get_coordinates(rings, return_index=True)
    same = ring_of[:-1] == ring_of[1:]
    p0, p1 = xy[:-1][same], xy[1:][same]
    piece = ring_piece[ring_of[:-1][same]]
    s = slab[piece]
    flat = np.abs(p0[:, 1] - p1[:, 1]) <= tol
    lo_a, hi_a = np.minimum(p0[:, 0], p1[:, 0]), np.maximum(p0[:, 0], p1[:, 0])
    top_cut = np.minimum(s + 1, len(cuts) - 1)
    on_top = flat & (s + 1 < len(cuts) - 1) & (np.abs(p0[:, 1] - cuts[top_cut]) <= tol)
    on_bottom = flat & (s > 0) & (np.abs(p0[:, 1] - cuts[s]) <= tol)
    tops: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    bottoms: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    top_len: dict[int, float] = defaultdict(float)
    bottom_len: dict[int, float] = defaultdict(float)
    for i in np.flatnonzero(on_top):
        tops[int(s[i]) + 1].append((int(piece[i]), lo_a[i], hi_a[i]))
        top_len[int(piece[i])] += hi_a[i] - lo_a[i]
    for i in np.flatnonzero(on_bottom):
        bottoms[int(s[i])].append((int(piece[i]), lo_a[i], hi_a[i]))
        bottom_len[int(piece[i])] += hi_a[i] - lo_a[i]
    shared: dict[tuple[int, int], float] = defaultdict(float)
    for cut, below in tops.items():
        for pa, la, ha in below:
            for pb, lb, hb in bottoms.get(cut, ()):
                shared[(pa, pb)] += max(0.0, min(ha, hb) - max(la, lb))
    links = {pair: length for pair, length in shared.items() if length > 10 * tol}
    jumps = {(a, b): max(top_len[a], bottom_len[b]) - length for (a, b), length in links.items()}
    return links, jumps


# ----------------------------------------------------------------------------- lines in a cell


def _cell_lines(
    cell: BaseGeometry, steps: list[float], nominal: float, swath: float, margin: float
) -> tuple[np.ndarray, float]:
    """Sweep lines (a_lo, a_hi, b) of one monotone cell, bottom to top, and the widest spacing.

    The cell's height is split at its width steps (when both sides keep at least a spacing),
    and lines are spread evenly over each stretch (spacing <= nominal). Line k serves the band of
    width `spacing` around it and spans that band's extent of the cell, so its swath rectangle
    contains the whole band even under slanted edges. Spacing 0 means only single lines.
    """
    a0, b0, a1, b1 = cell.bounds
    stops = [b0]
    for level in sorted(steps):
        if level - stops[-1] >= nominal and b1 - level >= nominal:
            stops.append(level)
    stops.append(b1)
    edges, centres, widest = [], [], 0.0
    for lo, hi in zip(stops, stops[1:], strict=False):
        h = hi - lo
        n = 1 if h <= swath else math.ceil(h / nominal - 1e-9)
        # h / n may exceed the nominal spacing by round-off; never report (or fly) wider
        spacing = h if n == 1 else min(h / n, nominal)
        if n > 1:
            widest = max(widest, spacing)
        k = np.arange(n)
        edges.append(np.column_stack([lo + spacing * k, lo + spacing * (k + 1)]))
        centres.append(lo + spacing * (k + 0.5))
    band = np.concatenate(edges)
    band[0, 0], band[-1, 1] = b0 - 1.0, b1 + 1.0  # outer bands reach past the cell
    bounds = _polygonal_bounds(
        shapely.intersection(cell, shapely.box(a0 - 1, band[:, 0], a1 + 1, band[:, 1]))
    )
    ok = ~np.isnan(bounds[:, 0])
    lines = np.column_stack([bounds[ok, 0] - margin, bounds[ok, 2] + margin, np.concatenate(centres)[ok]])
    return lines, widest


def _lay_lines(
    cells: _Cells, nominal: float, swath: float, margin: float
) -> tuple[list[tuple[np.ndarray, float]], set[tuple[int, int]]]:
    """Lines of every cell, dropping (degenerate) cells without any, adjacency renumbered."""
    laid = [
        _cell_lines(g, st, nominal, swath, margin) for g, st in zip(cells.geoms, cells.steps, strict=True)
    ]
    keep = [i for i, (lines, _) in enumerate(laid) if len(lines)]
    renum = {old: new for new, old in enumerate(keep)}
    adjacent = {(renum[a], renum[b]) for a, b in cells.adjacent if a in renum and b in renum}
    return [laid[i] for i in keep], adjacent


def _variants(lines: np.ndarray, router: _Router) -> list[np.ndarray]:
    """The four ways to fly a cell: bottom-up or top-down, first line started at either end.

    Each next line starts at its end nearer the last one's exit: plain alternation on uniform
    lines, and the short way round where the cell's width jumps. A leg between lines that would
    cross land is routed around it.
    """
    out = []
    for seq in (lines, lines[::-1]):
        for left_first in (True, False):
            pts = np.empty((2 * len(seq), 2))
            pts[:, 1] = np.repeat(seq[:, 2], 2)
            x = seq[0, 0] if left_first else seq[0, 1]
            for i, (lo, hi, _) in enumerate(seq):
                pts[2 * i, 0], pts[2 * i + 1, 0] = (lo, hi) if abs(lo - x) <= abs(hi - x) else (hi, lo)
                x = pts[2 * i + 1, 0]
            out.append(_fix_legs(pts, router))
    return out


def _fix_legs(pts: np.ndarray, router: _Router) -> np.ndarray:
    """Route the between-line legs (odd -> even points) that the router rejects."""
    if len(pts) <= 2 or not router.has_corners:  # no corner to go round: every route is straight
        return pts
    ok = router.legal(pts[1:-1:2], pts[2::2])
    if ok.all():
        return pts
    chunks = []
    for i in range(0, len(pts), 2):
        chunks.append(pts[i : i + 2])
        j = i // 2
        if i + 2 < len(pts) and not ok[j]:
            chunks.append(np.array(router.connect(pts[i + 1], pts[i + 2])[1:-1]).reshape(-1, 2))
    return np.concatenate(chunks)


# ----------------------------------------------------------------------------- connectors


class _Router:
    """Connectors between points near the polygon that do not cross land.

    A leg is legal when it stays within ``reach`` of the water and meets the water (grown by
    ``tol``) in at most one stretch: it may start or end off the water (line ends overshoot a
    slanted shore by up to half a band, and so do the legs between them) but never leaves the
    water and comes back, i.e. never crosses land in its middle. Longer routes bend at the
    polygon's reflex vertices (shortest paths inside a polygon only bend there).
    """

    def __init__(self, rot: Polygon, tol: float, reach: float) -> None:
        self.rot = rot
        self.has_corners = len(_reflex_vertices(rot)) > 0
        self.water = rot.buffer(tol)
        self.near = rot.buffer(reach)
        shapely.prepare(self.water)
        shapely.prepare(self.near)
        xy, ring = shapely.get_coordinates(shapely.get_rings(self.water), return_index=True)
        same = ring[:-1] == ring[1:]
        self._e0, self._e1 = xy[:-1][same], xy[1:][same]
        self._edges = shapely.STRtree(_segments(self._e0, self._e1))
        self._graph: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._routes: dict[tuple[float, float, float, float], list[np.ndarray]] = {}

    def legal(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Vectorised leg test for segments p[i] -> q[i]."""
        ok = np.ones(len(p), dtype=bool)
        real = np.flatnonzero(np.hypot(*(q - p).T) > 0)
        if len(real):
            good = shapely.covers(self.near, _segments(p[real], q[real]))
            idx = real[good]
            ok[real[~good]] = False
            ok[idx] = self._wet_stretches(p[idx], q[idx]) <= 1
        return ok

    def _wet_stretches(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """How many separate stretches of each segment p[i] -> q[i] lie on the water.

        Exact and vectorised: the segment's crossings with the water's boundary edges (from an
        STRtree) split it into intervals, whose midpoints say wet or dry; wet runs are counted.
        """
        n = len(p)
        if not n:
            return np.zeros(0, dtype=int)
        seg, edge = self._edges.query(_segments(p, q), predicate="intersects")
        d = q - p
        e0, e = self._e0[edge], self._e1[edge] - self._e0[edge]
        w = e0 - p[seg]
        denom = d[seg, 0] * e[:, 1] - d[seg, 1] * e[:, 0]
        dd = (d * d).sum(axis=1)[seg]
        cross = np.abs(denom) > 1e-12 * np.hypot(*d[seg].T) * np.hypot(*e.T)
        t_cross = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / np.where(cross, denom, 1.0)
        t_a = (w * d[seg]).sum(axis=1) / dd  # collinear overlap: both edge ends on the segment
        t_b = ((w + e) * d[seg]).sum(axis=1) / dd
        ids = np.concatenate([np.arange(n), np.arange(n), seg[cross], seg[~cross], seg[~cross]])
        ts = np.concatenate([np.zeros(n), np.ones(n), t_cross[cross], t_a[~cross], t_b[~cross]])
        ts = np.clip(ts, 0.0, 1.0)
        order = np.lexsort((ts, ids))
        ids, ts = ids[order], ts[order]
        inner = (ids[1:] == ids[:-1]) & (ts[1:] - ts[:-1] > 1e-12)
        iid, t0, t1 = ids[:-1][inner], ts[:-1][inner], ts[1:][inner]
        mid = p[iid] + d[iid] * ((t0 + t1) / 2)[:, None]
        wet = shapely.contains_xy(self.water, mid[:, 0], mid[:, 1])
        starts = wet & np.concatenate([[True], ~wet[:-1] | (iid[1:] != iid[:-1])])
        return np.bincount(iid[starts], minlength=n)

    def graph(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(nodes, all-pairs distances, next hop) over the reflex vertices, built once."""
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

    def connect(self, p: np.ndarray, q: np.ndarray) -> list[np.ndarray]:
        """Route p -> q: straight when legal, else through reflex vertices; straight as a last
        resort when no route exists (flying it beats failing the plan; unseen in fuzzing)."""
        key = (float(p[0]), float(p[1]), float(q[0]), float(q[1]))
        back = (key[2], key[3], key[0], key[1])
        if back in self._routes:  # the four variants of a cell share most of their legs
            return self._routes[back][::-1]
        if key not in self._routes:
            self._routes[key] = self._connect(p, q)
        return self._routes[key]

    def _connect(self, p: np.ndarray, q: np.ndarray) -> list[np.ndarray]:
        if self.legal(p[None], q[None])[0]:
            return [p, q]
        nodes = self.graph()[0]
        if not len(nodes):
            return [p, q]
        # Detours are local as a rule: try the nearest corners before all of them.
        ends = np.array([p, q])
        near = np.argsort(np.hypot(*(nodes[None, :, :] - ends[:, None, :]).transpose(2, 0, 1)).min(axis=0))
        for pool in (near[:_NEAR_CORNERS], near) if len(nodes) > _NEAR_CORNERS else (near,):
            route = self._route_via(p, q, np.sort(pool))
            if route is not None:
                return route
        return [p, q]

    def _route_via(self, p: np.ndarray, q: np.ndarray, pool: np.ndarray) -> list[np.ndarray] | None:
        """Shortest p -> reflex vertices -> q using only the vertices in ``pool`` to get on/off."""
        nodes, dist, hop = self.graph()
        cand = nodes[pool]
        r = len(pool)
        via: list[list[np.ndarray]] = [[], []]  # a point that sees no vertex steps onto the shore first
        legs = []
        for k, x in enumerate((p, q)):
            seen = self.legal(np.repeat(x[None], r, axis=0), cand)
            extra = 0.0
            if not seen.any():
                shore = np.asarray(nearest_points(self.rot.boundary, Point(x))[0].coords[0])
                extra = float(np.hypot(*(shore - x)))
                seen = self.legal(np.repeat(shore[None], r, axis=0), cand)
                via[k], x = [shore], shore
            legs.append(np.where(seen, np.hypot(*(cand - x).T) + extra, np.inf))
        cost = legs[0][:, None] + dist[np.ix_(pool, pool)] + legs[1][None, :]
        a, b = (int(x) for x in np.unravel_index(int(np.argmin(cost)), cost.shape))
        if not np.isfinite(cost[a, b]):
            return None
        s, t = int(pool[a]), int(pool[b])
        hops = [s]
        while hops[-1] != t:
            hops.append(int(hop[hops[-1], t]))
        return [p, *via[0], *(nodes[h] for h in hops), *via[1], q]


def _reflex_vertices(rot: Polygon) -> np.ndarray:
    """Vertices where the water turns clockwise (exterior CCW, holes CW): the corners of land."""
    g = orient(rot, sign=1.0)
    out = []
    for ring in [g.exterior, *g.interiors]:
        c = np.asarray(ring.coords)[:-1]
        d0, d1 = c - _prev(c), _next(c) - c
        cross = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
        out.append(c[cross < -1e-12 * np.hypot(*d0.T) * np.hypot(*d1.T)])
    return np.concatenate(out)


# ----------------------------------------------------------------------------- touring the cells

# Above this many cell corners, connector estimates are straight-line (all-pairs over the
# corner graph is cubic); routes themselves are still found for the connectors flown.
_MAX_GRAPH_CORNERS = 1000
_ALL_PAIRS_CORNERS = 64


@dataclass(frozen=True)
class _Costs:
    """Tour costs over states k = 4 * cell + variant."""

    first: np.ndarray  # dist(start_hint, entry of k)
    own: np.ndarray  # length flown inside state k
    last: np.ndarray  # dist(exit of k, end_hint)
    trans: np.ndarray  # connector estimate from the exit of state i to the entry of state j

    def total(self, states: list[int]) -> float:
        cost = self.first[states[0]] + self.own[states].sum() + self.last[states[-1]]
        return float(cost + sum(self.trans[a, b] for a, b in zip(states, states[1:], strict=False)))


def _tour(
    cells: list[list[np.ndarray]],
    adjacent: set[tuple[int, int]],
    router: _Router,
    start: np.ndarray,
    end: np.ndarray,
) -> np.ndarray:
    """Order the cells and pick each one's variant; the whole path in the rotated frame."""
    flat = [p for variants in cells for p in variants]
    entry = np.array([p[0] for p in flat])
    exit_ = np.array([p[-1] for p in flat])
    own = np.array([_length(p) for p in flat])
    first = np.hypot(*(entry - start).T)
    last = np.hypot(*(exit_ - end).T)
    if len(cells) == 1:
        return flat[int(np.argmin(first + own + last))]
    k = len(flat)
    corners, corner_of = np.unique(np.concatenate([entry, exit_]), axis=0, return_inverse=True)
    corner_of = corner_of.ravel()
    corner_cell = np.zeros(len(corners), dtype=int)
    corner_cell[corner_of] = np.concatenate([np.arange(k) // 4] * 2)
    dist = _corner_distances(corners, corner_cell, adjacent, router)
    costs = _Costs(first, own, last, dist[np.ix_(corner_of[k:], corner_of[:k])])
    states = min((_best_variants(o, costs) for o in _greedy_orders(len(cells), costs)), key=costs.total)
    parts = [flat[states[0]]]
    for a, b in zip(states, states[1:], strict=False):
        parts.append(np.array(router.connect(exit_[a], entry[b])[1:-1]).reshape(-1, 2))
        parts.append(flat[b])
    return np.concatenate(parts)


def _corner_distances(
    corners: np.ndarray, cell: np.ndarray, adjacent: set[tuple[int, int]], router: _Router
) -> np.ndarray:
    """Estimated water distances between all cell corners.

    Shortest paths over a sparse graph: corners of one cell are joined straight (the cell is
    water), corners of adjacent cells by legal straight legs (or, if none is legal, the routed
    length of the closest pair). Unreachable pairs fall back to three times the straight line.
    """
    n = len(corners)
    straight = np.hypot(corners[:, None, 0] - corners[None, :, 0], corners[:, None, 1] - corners[None, :, 1])
    if n > _MAX_GRAPH_CORNERS:
        return straight
    d = np.where(cell[:, None] == cell[None, :], straight, np.inf)
    pairs = [
        (i, j) for ci, cj in adjacent for i in np.flatnonzero(cell == ci) for j in np.flatnonzero(cell == cj)
    ]
    if n <= _ALL_PAIRS_CORNERS:  # few cells: every straight leg is worth a look, not just neighbours'
        pairs += [(i, j) for i, j in zip(*np.triu_indices(n, 1), strict=True) if cell[i] != cell[j]]
    if pairs:
        i, j = np.array(pairs).T
        ok = router.legal(corners[i], corners[j])
        d[i[ok], j[ok]] = d[j[ok], i[ok]] = straight[i[ok], j[ok]]
        for ci, cj in adjacent:
            sel = (cell[i] == ci) & (cell[j] == cj)
            if sel.any() and not ok[sel].any():
                m = int(np.argmin(np.where(sel, straight[i, j], np.inf)))
                d[i[m], j[m]] = d[j[m], i[m]] = _length(
                    np.array(router.connect(corners[i[m]], corners[j[m]]))
                )
    for via in range(n):  # Floyd-Warshall, one vectorised relaxation per pivot
        d = np.minimum(d, d[:, via, None] + d[None, via, :])
    return np.where(np.isfinite(d), d, 3 * straight)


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
