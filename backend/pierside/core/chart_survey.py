"""A survey on the chart: cover the part of the area its vehicles may work in, and say what was cut.

The contract: a survey covers 99 % of its area less the keep-out areas less the water known to be
shallower than its vehicle's `min_depth_m`. The workable part differs by vehicle only where the
area holds water between their depths, so the vehicles that may fly a survey are those whose
workable part is the same (within WORKABLE_TOL of its area): the largest such group, the
shallowest-going on a tie. The path is planned on that part, less SURVEY_CLEARANCE_M; line ends
that overshoot into what is forbidden (the boustrophedon's lines reach past slanted edges) are
cut back and the gaps flown round on the sea graph; the parts of a split area are joined the same
way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import substring

from .chart import SURVEY_CLEARANCE_M, Chart
from .coverage import plan_coverage
from .seagraph import SeaGraph

WORKABLE_TOL = 0.002  # two vehicles' workable parts this close (of the area) are one
MIN_PART_M2 = 1.0  # slivers smaller than this are not surveyed (the rule's 1 % absorbs them)
SURVEY_GRAPH_MARGIN_M = 2.0  # a survey's own detours keep this from what is forbidden
XY = tuple[float, float]


@dataclass
class ChartedSurvey:
    path: list[XY] | None  # None: nothing left to work in
    vehicles: set[str]  # who may fly it
    depth_m: float  # the depth the path keeps to
    cut: dict[str, float] = field(default_factory=dict)  # m² left out, per keep-out id / 'shallow' / 'unknown'
    area_m2: float = 0.0
    workable_m2: float = 0.0


def survey_on_chart(
    chart: Chart, area_xy: Polygon, swath_m: float, needs: dict[str, float], hint: XY,
) -> ChartedSurvey:
    """`needs`: each capable vehicle's least depth. Returns the path and who may fly it."""
    by_depth: dict[float, list[str]] = {}
    for vid, d in needs.items():
        by_depth.setdefault(round(float(d), 3), []).append(vid)
    depths = sorted(by_depth) or [0.0]
    parts = {d: chart.workable(area_xy, d) for d in depths}
    total = area_xy.area
    # groups of consecutive depths whose workable parts agree (they only shrink with depth)
    best: tuple[int, float, list[float]] | None = None
    for i, d0 in enumerate(depths):
        group = [d for d in depths[i:] if parts[d0][0].area - parts[d][0].area <= WORKABLE_TOL * total]
        n = sum(len(by_depth[d]) for d in group)
        if best is None or n > best[0]:
            best = (n, d0, group)
    assert best is not None
    _, d0, group = best
    keep = max(group)
    region, cut = parts[keep]
    vehicles = {v for d in group for v in by_depth.get(d, [])}
    out = ChartedSurvey(None, vehicles, keep, cut, total, region.area)
    if region.is_empty or region.area < MIN_PART_M2:
        return out
    graph = chart.graph(keep, SURVEY_GRAPH_MARGIN_M)
    clear = region.difference(chart.forbidden(keep).buffer(SURVEY_CLEARANCE_M))
    polys = [p for p in getattr(clear, "geoms", [clear]) if isinstance(p, Polygon) and p.area >= MIN_PART_M2]
    if not polys:
        return out
    paths = []
    for poly in polys:
        try:
            cov = plan_coverage(shapely.make_valid(poly) if not poly.is_valid else poly, swath_m,
                                start_hint=hint, end_hint=hint)
        except ValueError:
            continue
        fixed = clear_path(cov.path, graph)
        if fixed is not None and len(fixed) >= 2:
            paths.append(fixed)
    if not paths:
        return out
    out.path = _join(paths, graph, hint)
    return out


def clear_path(path: list[XY], graph: SeaGraph) -> list[XY] | None:
    """The path with what crosses the hard region cut out and the gaps flown round on `graph`."""
    # cut at the hard region itself: the cut points then lie a few centimetres outside what the
    # graph's legs are tested against (`hard_test`), so a way out of them exists
    hard = graph.hard
    if hard.is_empty:
        return list(path)
    pts = np.asarray(path, dtype=float)
    segs = shapely.linestrings(np.stack([pts[:-1], pts[1:]], axis=1))
    shapely.prepare(hard)
    bad = shapely.intersects(segs, hard)
    if not bad.any():
        return [tuple(p) for p in pts]  # type: ignore[misc]
    pieces: list[list[XY]] = []  # stretches of legal path, in order
    current: list[XY] = []
    for k in range(len(pts) - 1):
        p, q = tuple(pts[k]), tuple(pts[k + 1])
        if not bad[k]:
            if not current:
                current = [p]
            current.append(q)
            continue
        seg = LineString([p, q])
        rest = seg.difference(hard)
        stretches = sorted(
            (g for g in getattr(rest, "geoms", [rest]) if isinstance(g, LineString) and g.length > 1e-6),
            key=lambda g: seg.project(Point(g.coords[0])),
        )
        for g in stretches:
            a, b = g.coords[0], g.coords[-1]
            if current and math.dist(current[-1], a) < 1e-6:
                current.append(b)
            else:
                if current:
                    pieces.append(current)
                current = [a, b]
    if current:
        pieces.append(current)
    pieces = [pc for pc in pieces if len(pc) >= 2]
    if not pieces:
        return None
    out = list(pieces[0])
    for pc in pieces[1:]:
        way = _around(out[-1], pc[0], hard) or graph.way(out[-1], pc[0])
        if way is None:  # no way to this stretch (a pocket between shoals): left out
            continue
        out.extend(way[1:-1])
        out.extend(pc)
    return out


AROUND_M = 0.1  # a survey line cut at a shoal goes round it this far outside its edge


def _around(p: XY, q: XY, hard: BaseGeometry) -> list[XY] | None:
    """The short way from p to q along the edge of the one obstacle between them, else None."""
    seg = LineString([p, q])
    parts = [g for g in getattr(hard, "geoms", [hard]) if g.intersects(seg)]
    if len(parts) != 1:
        return None
    grown = parts[0].buffer(AROUND_M, quad_segs=2)
    if grown.geom_type != "Polygon":
        return None
    ring = min([grown.exterior, *grown.interiors], key=lambda r: r.distance(Point(p)) + r.distance(Point(q)))
    L = ring.length
    a, b = ring.project(Point(p)), ring.project(Point(q))
    best: list[XY] | None = None
    for way in (_walk(ring, a, b, L), _walk(ring, b, a, L)[::-1]):
        cand = [p, *way, q]
        line = LineString(cand)
        if line.intersects(hard) and line.intersection(hard).length > 1e-3:
            continue
        if best is None or line.length < LineString(best).length:
            best = cand
    return best


def _walk(ring: BaseGeometry, a: float, b: float, L: float) -> list[XY]:
    """Points of `ring` from arc position a forward to b (wrapping past the ring's start)."""
    parts = [substring(ring, a, b)] if a <= b else [substring(ring, a, L), substring(ring, 0.0, b)]
    out: list[XY] = []
    for g in parts:
        out.extend(tuple(c) for c in g.coords)  # type: ignore[misc]
    return out


def _join(paths: list[list[XY]], graph: SeaGraph, hint: XY) -> list[XY]:
    """Chain the parts' paths nearest first from `hint`, each flown in its nearer direction."""
    left = list(paths)
    here = hint
    out: list[XY] = []
    while left:
        k, rev = min(((i, r) for i in range(len(left)) for r in (False, True)),
                     key=lambda ir: math.dist(here, left[ir[0]][-1 if ir[1] else 0]))
        p = left.pop(k)
        if rev:
            p = p[::-1]
        if out:
            way = graph.way(out[-1], p[0])
            if way is None:
                continue
            out.extend(way[1:-1])
        out.extend(p)
        here = out[-1]
    return out


def describe_cut(task_id: str, cut: dict[str, float], total_m2: float, depth_m: float,
                 who: str, reasons: dict[str, str]) -> str | None:
    """What the plan left out of a survey, in words an operator reads."""
    if not cut or total_m2 <= 0:
        return None
    words = []
    for key, m2 in sorted(cut.items(), key=lambda kv: -kv[1]):
        pct = 100.0 * m2 / total_m2
        if pct < 0.05:
            continue
        if key == "shallow":
            words.append(f"{pct:.0f} % is shallower than the {depth_m:g} m {who} needs")
        elif key == "unknown":
            words.append(f"{pct:.0f} % has no known depth (surveyed as if deep enough)")
        else:
            why = reasons.get(key) or "keep-out area"
            words.append(f"{pct:.0f} % lies in keep-out area {key!r} ({why})")
    if not words:
        return None
    left = sum(m2 for k, m2 in cut.items() if k != "unknown")
    return f"{task_id}: " + "; ".join(words) + f"; surveyed {100.0 * (1 - left / total_m2):.0f} %"
