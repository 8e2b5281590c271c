"""Survey coverage planner: the contract's swath rule, sweep geometry, cells, hints, splitting."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString, MultiPoint, Point, Polygon, box

from pierside.core.coverage import CoveragePlan, coverage_fraction, plan_coverage, split_area
from pierside.core.geo import LocalFrame

# Our own margin over the contract's 99 %: what the planner must reach in its own frame.
OWN_FRAME_MIN = 0.997

L_SHAPE = Polygon([(0, 0), (300, 0), (300, 100), (100, 100), (100, 300), (0, 300)])
U_SHAPE = Polygon([(0, 0), (300, 0), (300, 300), (200, 300), (200, 100), (100, 100), (100, 300), (0, 300)])
U_GAP = box(100, 100, 200, 300)  # the land between the U's arms
HOLED = Polygon(box(0, 0, 400, 300).exterior, [box(150, 100, 250, 200).exterior.coords[::-1]])
HOLE = box(150, 100, 250, 200)


# ----------------------------------------------------------------------------- helpers


def contract_coverage(path: list[tuple[float, float]], poly: Polygon, swath: float) -> float:
    """The rule exactly as the outside checker states it (independent of coverage_fraction)."""
    return LineString(path).buffer(swath / 2.0, cap_style=2).intersection(poly).area / poly.area


def segments(path: list[tuple[float, float]]) -> np.ndarray:
    pts = np.asarray(path)
    return shapely.linestrings(np.stack([pts[:-1], pts[1:]], axis=1))


def segments_outside(plan: CoveragePlan, poly: Polygon, dist: float) -> int:
    """How many path segments leave ``poly`` buffered by ``dist``."""
    return int((~shapely.covers(poly.buffer(dist), segments(plan.path))).sum())


def crosses_land(a: tuple[float, float], b: tuple[float, float], poly: Polygon, swath: float) -> bool:
    """Does segment a-b leave the water and come back, over more than a sliver of land?"""
    seg = LineString([a, b])
    if seg.length == 0:
        return False
    wet = [g for g in shapely.get_parts(seg.intersection(poly.buffer(1e-3 * swath))) if g.length > 1e-6]
    spans = sorted(sorted((seg.project(Point(g.coords[0])), seg.project(Point(g.coords[-1])))) for g in wet)
    return any(nxt[0] - cur[1] > 0.01 * swath for cur, nxt in zip(spans, spans[1:], strict=False))


def sweep_direction(plan: CoveragePlan) -> np.ndarray:
    h = math.radians(plan.heading_deg)
    return np.array([math.sin(h), math.cos(h)])


def non_line_segments(plan: CoveragePlan) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Segments that are not sweep lines: turns between lines and connectors between cells."""
    u = sweep_direction(plan)
    out = []
    for a, b in zip(plan.path, plan.path[1:], strict=False):
        d = np.subtract(b, a)
        if abs(d[0] * u[1] - d[1] * u[0]) > 1e-6 * max(1.0, float(np.hypot(*d))):
            out.append((a, b))
    return out


def assert_well_formed(plan: CoveragePlan, poly: Polygon, swath: float) -> None:
    pts = np.asarray(plan.path)
    assert len(pts) >= 2
    assert (np.hypot(*np.diff(pts, axis=0).T) > 0).all(), "duplicate consecutive points"
    assert plan.length_m == pytest.approx(LineString(plan.path).length)
    assert plan.coverage == pytest.approx(contract_coverage(plan.path, poly, swath), abs=1e-9)
    assert plan.coverage >= OWN_FRAME_MIN
    assert 0 < plan.spacing_m <= swath
    assert 0 <= plan.heading_deg < 180
    assert plan.lines >= plan.cells >= 1
    assert segments_outside(plan, poly, swath) == 0


def naive_sweep(x0: float, x1: float, y0: float, y1: float, spacing: float) -> list[tuple[float, float]]:
    """Lawnmower with lines along y (across the long x axis of a wide rectangle)."""
    n = math.ceil((x1 - x0) / spacing)
    s = (x1 - x0) / n
    path: list[tuple[float, float]] = []
    for k in range(n):
        x = x0 + s * (k + 0.5)
        path += [(x, y0), (x, y1)] if k % 2 == 0 else [(x, y1), (x, y0)]
    return path


# ----------------------------------------------------------------------------- rectangles


def test_rectangle_lines_run_along_the_long_side():
    poly = box(0, 0, 400, 100)
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.heading_deg == pytest.approx(90.0)  # east-west lines
    assert plan.cells == 1
    assert plan.lines == math.ceil(100 / 9.0)  # width / (swath * (1 - overlap))
    ys = {round(y, 6) for _, y in plan.path}
    assert len(ys) == plan.lines
    xs = [x for x, _ in plan.path]
    assert min(xs) <= 0 and max(xs) >= 400  # lines reach both short sides


@pytest.mark.parametrize(
    ("width", "swath", "overlap"),
    [(100, 10, 0.1), (250, 7, 0.2), (1000, 5, 0.1), (90, 10, 0.0), (333, 30, 0.5)],
)
def test_line_count_is_width_over_spacing(width, swath, overlap):
    poly = box(0, 0, 3 * width, width)
    plan = plan_coverage(poly, swath, overlap=overlap)
    assert plan.lines == math.ceil(width / (swath * (1 - overlap)) - 1e-9)
    assert plan.spacing_m <= swath * (1 - overlap) + 1e-9
    assert plan.spacing_m == pytest.approx(width / plan.lines)
    assert plan.coverage >= OWN_FRAME_MIN


def test_spacing_never_exceeds_swath_even_without_overlap():
    poly = box(0, 0, 500, 205)
    plan = plan_coverage(poly, 10.0, overlap=0.0)
    assert plan.spacing_m <= 10.0
    assert plan.lines == 21
    assert plan.coverage >= OWN_FRAME_MIN


@pytest.mark.parametrize("angle", [0, 7.5, 15, 30, 44, 45, 60, 89, 90, 121, 150, 179])
def test_rotated_rectangles(angle):
    base = box(0, 0, 600, 150)
    poly = affinity.rotate(base, angle, origin=(0, 0))
    plan = plan_coverage(poly, 12.0)
    assert_well_formed(plan, poly, 12.0)
    assert plan.cells == 1
    assert plan.lines == plan_coverage(base, 12.0).lines
    # the long side's direction, as a compass axis (clockwise from north, mod 180)
    expected = (90.0 - angle) % 180.0
    diff = abs(plan.heading_deg - expected) % 180.0
    assert min(diff, 180.0 - diff) < 1e-6


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(0, 180),
    w=st.floats(30, 2000),
    h=st.floats(30, 2000),
    swath=st.floats(2, 60),
    overlap=st.sampled_from([0.0, 0.1, 0.25]),
)
def test_property_rotated_rectangles(angle, w, h, swath, overlap):
    poly = affinity.rotate(box(0, 0, w, h), angle, origin="centroid")
    plan = plan_coverage(poly, swath, overlap=overlap)
    assert_well_formed(plan, poly, swath)
    short = min(w, h)
    expected = 1 if short <= swath else math.ceil(short / (swath * (1 - overlap)) - 1e-9)
    assert abs(plan.lines - expected) <= 1  # a near-square may round either way


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    pts=st.lists(st.tuples(st.floats(0, 1000), st.floats(0, 1000)), min_size=3, max_size=12),
    swath=st.floats(3, 50),
)
def test_property_convex_polygons(pts, swath):
    poly = MultiPoint(pts).convex_hull
    assume(isinstance(poly, Polygon) and poly.area > 500)
    plan = plan_coverage(poly, swath)
    assert_well_formed(plan, poly, swath)
    assert plan.cells == 1
    # line ends overshoot a slanted shore by at most half a band (plus a small margin)
    assert segments_outside(plan, poly, 0.52 * swath) == 0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    a=st.tuples(st.floats(0, 800), st.floats(0, 800)),
    b=st.tuples(st.floats(0, 800), st.floats(0, 800)),
    c=st.tuples(st.floats(0, 800), st.floats(0, 800)),
    swath=st.floats(3, 40),
)
def test_property_triangles(a, b, c, swath):
    poly = Polygon([a, b, c])
    assume(poly.is_valid and poly.area > 200)
    plan = plan_coverage(poly, swath)
    assert_well_formed(plan, poly, swath)
    assert segments_outside(plan, poly, 0.52 * swath) == 0


def test_triangle_lines_follow_its_slanted_edges():
    poly = Polygon([(0, 0), (400, 0), (100, 250)])
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.heading_deg == pytest.approx(90.0)  # lines parallel to the base: minimum width
    # lines shrink toward the apex: the top line is much shorter than the bottom one
    u = sweep_direction(plan)
    lines = [(a, b) for a, b in zip(plan.path, plan.path[1:], strict=False) if abs(a[1] - b[1]) < 1e-9]
    lengths = sorted(lines, key=lambda s: s[0][1])
    first, last = lengths[0], lengths[-1]
    assert abs(np.dot(np.subtract(first[1], first[0]), u)) > 5 * abs(np.dot(np.subtract(last[1], last[0]), u))


# ----------------------------------------------------------------------------- thin areas


@pytest.mark.parametrize("angle", [0, 33, 90, 145])
def test_thin_polygon_gets_one_line_along_its_axis(angle):
    base = box(0, 0, 800, 7)
    poly = affinity.rotate(base, angle, origin=(0, 0))
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.lines == 1 and plan.cells == 1
    assert len(plan.path) == 2
    assert plan.length_m == pytest.approx(800 + 2 * 0.1, abs=1e-6)  # plus the end margins
    expected = (90.0 - angle) % 180.0
    diff = abs(plan.heading_deg - expected) % 180.0
    assert min(diff, 180 - diff) < 1e-6


@pytest.mark.parametrize(
    "poly",
    [
        Polygon([(0, 0), (900, 300), (903, 309), (3, 9)]),  # a slanted sliver, not a rectangle
        Polygon([(0, 0), (700, 0), (350, 6)]),  # a flat triangle
        Polygon([(0, 0), (400, 0), (400, 4), (200, 8), (0, 4)]),  # a shallow roof
    ],
)
def test_areas_narrower_than_the_swath_get_a_single_line(poly):
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.lines == 1 and len(plan.path) == 2


# ----------------------------------------------------------------------------- concave and holed


@pytest.mark.parametrize("angle", [0, 17, 45, 90, 133, 200])
def test_l_shape(angle):
    poly = affinity.rotate(L_SHAPE, angle, origin=(0, 0))
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.cells >= 2  # the min-width sweep (diagonal) meets the inner corner
    for a, b in non_line_segments(plan):
        assert not crosses_land(a, b, poly, 10.0)


@pytest.mark.parametrize("angle", [0, 17, 45, 90, 133, 271])
def test_u_shape_never_flies_across_the_gap(angle):
    poly = affinity.rotate(U_SHAPE, angle, origin=(0, 0))
    gap = affinity.rotate(U_GAP, angle, origin=(0, 0))
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    # the land between the arms, a little more than half a swath in from its shores
    assert not LineString(plan.path).intersects(gap.buffer(-0.6 * 10.0))
    for a, b in zip(plan.path, plan.path[1:], strict=False):
        assert not crosses_land(a, b, poly, 10.0)


def test_wide_u_shape_makes_separate_cells_for_the_arms():
    poly = Polygon([(0, 0), (600, 0), (600, 200), (400, 200), (400, 100), (200, 100), (200, 200), (0, 200)])
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.cells == 3  # the base and the two arms
    assert not LineString(plan.path).intersects(box(200, 100, 400, 200).buffer(-6.0))


@pytest.mark.parametrize("angle", [0, 17, 45, 90, 133])
def test_polygon_with_a_hole(angle):
    poly = affinity.rotate(HOLED, angle, origin=(0, 0))
    hole = affinity.rotate(HOLE, angle, origin=(0, 0))
    plan = plan_coverage(poly, 10.0)
    assert_well_formed(plan, poly, 10.0)
    assert plan.cells >= 2
    assert not LineString(plan.path).intersects(hole.buffer(-0.6 * 10.0))
    for a, b in zip(plan.path, plan.path[1:], strict=False):
        assert not crosses_land(a, b, poly, 10.0)


def test_round_island_in_a_round_bay():
    poly = Polygon(Point(0, 0).buffer(500).exterior, [Point(100, 50).buffer(120).exterior.coords[::-1]])
    plan = plan_coverage(poly, 20.0)
    assert_well_formed(plan, poly, 20.0)
    assert not LineString(plan.path).intersects(Point(100, 50).buffer(120 - 12))
    for a, b in non_line_segments(plan):
        assert not crosses_land(a, b, poly, 20.0)


def test_connectors_between_cells_go_round_land():
    # two basins joined by a channel at the bottom; lines run east-west, so the basins are cells
    poly = Polygon([(0, 0), (1000, 0), (1000, 400), (700, 400), (700, 60), (300, 60), (300, 400), (0, 400)])
    plan = plan_coverage(poly, 20.0, start_hint=(0, 400), end_hint=(1000, 400))
    assert_well_formed(plan, poly, 20.0)
    assert plan.cells >= 2
    land = box(300, 60, 700, 400)
    assert not LineString(plan.path).intersects(land.buffer(-12.0))
    for a, b in non_line_segments(plan):
        assert not crosses_land(a, b, poly, 20.0)


# ----------------------------------------------------------------------------- entry and exit


@pytest.mark.parametrize("corner", [(0, 0), (500, 0), (500, 120), (0, 120)])
def test_entry_is_the_corner_nearest_the_start_hint(corner):
    poly = box(0, 0, 500, 120)
    hint = (corner[0] + (-50 if corner[0] == 0 else 50), corner[1] + (-50 if corner[1] == 0 else 50))
    plan = plan_coverage(poly, 10.0, start_hint=hint)
    corners = [(0, 0), (500, 0), (500, 120), (0, 120)]
    nearest = min(corners, key=lambda c: math.dist(c, plan.path[0]))
    assert nearest == corner
    assert math.dist(plan.path[0], corner) < 10.0  # within a swath of the polygon's corner
    # and it beats every other plan of this area on the hint distance
    for other in corners:
        if other != corner:
            alt = plan_coverage(poly, 10.0, start_hint=(other[0] * 1.1 - 25, other[1] * 1.1 - 25))
            assert math.dist(hint, plan.path[0]) < math.dist(hint, alt.path[0])


@pytest.mark.parametrize("corner", [(0, 0), (500, 0), (500, 120), (0, 120)])
def test_exit_is_the_corner_nearest_the_end_hint(corner):
    poly = box(0, 0, 500, 120)
    plan = plan_coverage(poly, 10.0, end_hint=corner)  # start defaults to the centroid
    assert math.dist(plan.path[-1], corner) < 10.0


def test_hints_pick_the_cheapest_of_the_four_variants():
    poly = box(0, 0, 500, 130)
    start, end = (-100.0, 60.0), (650.0, 200.0)
    plan = plan_coverage(poly, 10.0, start_hint=start, end_hint=end)
    cost = math.dist(start, plan.path[0]) + math.dist(plan.path[-1], end)
    for s in [(0, 0), (500, 0), (500, 130), (0, 130)]:
        for e in [(0, 0), (500, 0), (500, 130), (0, 130)]:
            alt = plan_coverage(poly, 10.0, start_hint=s, end_hint=e)
            assert cost <= math.dist(start, alt.path[0]) + math.dist(alt.path[-1], end) + 1e-6


def test_default_hints_are_the_centroid():
    poly = box(0, 0, 500, 130)
    c = (poly.centroid.x, poly.centroid.y)
    assert plan_coverage(poly, 10.0).path == plan_coverage(poly, 10.0, start_hint=c, end_hint=c).path


def test_reversed_plan():
    poly = box(0, 0, 300, 100)
    plan = plan_coverage(poly, 10.0, start_hint=(0, 0))
    back = plan.reversed()
    assert back.path == plan.path[::-1]
    assert back.length_m == plan.length_m and back.coverage == plan.coverage
    assert (back.lines, back.cells, back.heading_deg, back.spacing_m) == (
        plan.lines,
        plan.cells,
        plan.heading_deg,
        plan.spacing_m,
    )
    assert back.reversed() == plan


# ----------------------------------------------------------------------------- efficiency


def test_shorter_than_sweeping_the_wrong_way_on_a_long_thin_area():
    poly = box(0, 0, 1500, 120)
    swath = 20.0
    plan = plan_coverage(poly, swath)
    naive = naive_sweep(0, 1500, 0, 120, swath * 0.9)
    assert contract_coverage(naive, poly, swath) >= 0.99  # a fair rival: it covers the area too
    assert plan.length_m < LineString(naive).length
    assert 5 * plan.lines < len(naive) // 2  # 7 long lines instead of 84 short ones


def test_one_square_km_with_a_camera_swath_is_fast():
    poly = box(0, 0, 1000, 1000)
    t0 = time.perf_counter()
    plan = plan_coverage(poly, 5.0)
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.0, f"took {elapsed:.2f} s"
    assert plan.lines == math.ceil(1000 / 4.5)
    assert plan.coverage >= OWN_FRAME_MIN


def test_area_too_large_for_the_swath():
    with pytest.raises(ValueError, match=r"area too large for the swath: \d+ lines"):
        plan_coverage(box(0, 0, 50_000, 50_000), 1.0)


# ----------------------------------------------------------------------------- a real harbour


def leixoes_harbour() -> tuple[Polygon, list[tuple[float, float]]]:
    """A basin the size of Leixões' outer harbour, in lon/lat: a pier juts in, a rock stands."""
    frame = LocalFrame(-8.70, 41.18)
    outline = Polygon(
        [(0, 0), (1400, -80), (1500, 700), (900, 900), (850, 450), (780, 450), (760, 950), (-100, 800)],
        [Point(300, 350).buffer(60, quad_segs=4).exterior.coords[::-1]],
    )
    assert outline.is_valid
    lonlat = frame.geom_to_lonlat(outline)
    depots = [frame.to_lonlat((-300, -200)), frame.to_lonlat((-250, -150))]
    return lonlat, depots  # type: ignore[return-value]


@pytest.mark.parametrize("swath", [5.0, 30.0])
def test_harbour_in_lonlat_survives_another_frame(swath):
    area_ll, depots = leixoes_harbour()
    planning = LocalFrame.around(area_ll.exterior.coords)
    poly = planning.geom_to_xy(area_ll)
    hint = planning.to_xy(depots[0])
    plan = plan_coverage(poly, swath, start_hint=hint, end_hint=hint)
    assert_well_formed(plan, poly, swath)
    path_ll = planning.path_to_lonlat(plan.path)
    # the outside checker projects around the depots' mean, here some 2 km away
    centre = (sum(d[0] for d in depots) / 2, sum(d[1] for d in depots) / 2)
    far = LocalFrame(*planning.to_lonlat(np.add(planning.to_xy(centre), (1500, -1300))))
    assert math.dist(far.to_xy(planning.to_lonlat((0, 0))), (0, 0)) > 1900
    for checker in (LocalFrame(*centre), far):
        cov = contract_coverage([checker.to_xy(p) for p in path_ll], checker.geom_to_xy(area_ll), swath)
        assert cov >= 0.99
        assert cov >= OWN_FRAME_MIN
    assert plan.cells >= 3  # the pier and the rock split the basin
    # no turn or connector crosses the pier or the rock
    for a, b in non_line_segments(plan):
        assert not crosses_land(a, b, poly, swath)
    # one end of the survey is on the depots' side of a 2 km basin; with the exit wanted on the
    # far side, the entry is the near end (cell order may trade a longer approach for shorter
    # connectors, so "near" is relative)
    far = max(poly.exterior.coords, key=lambda c: math.dist(c, hint))
    span = math.dist(far, hint)
    assert min(math.dist(plan.path[0], hint), math.dist(plan.path[-1], hint)) < 0.25 * span
    away = plan_coverage(poly, swath, start_hint=hint, end_hint=far)
    assert math.dist(away.path[0], hint) < math.dist(away.path[-1], hint)
    assert math.dist(away.path[-1], far) < math.dist(away.path[0], far)
    assert math.dist(away.path[0], hint) < 0.5 * span


# ----------------------------------------------------------------------------- the helper


def test_coverage_fraction_matches_the_rule():
    poly = box(0, 0, 100, 100)
    assert coverage_fraction([(0, 25), (100, 25)], poly, 50.0) == pytest.approx(0.5)
    assert coverage_fraction([(0, 50), (100, 50)], poly, 100.0) == pytest.approx(1.0)
    # flat caps: a line stopping at x=50 covers nothing beyond it
    assert coverage_fraction([(0, 50), (50, 50)], poly, 100.0) == pytest.approx(0.5)
    assert coverage_fraction([(10, 10)], poly, 10.0) == 0.0
    assert coverage_fraction([(10, 10), (10, 10)], poly, 10.0) == 0.0
    path = [(0, 10), (100, 10), (100, 30), (0, 30)]
    assert coverage_fraction(path, poly, 20.0) == pytest.approx(contract_coverage(path, poly, 20.0))


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("swath", [0.0, -5.0, float("nan"), float("inf")])
def test_rejects_bad_swath(swath):
    with pytest.raises(ValueError, match="swath"):
        plan_coverage(box(0, 0, 10, 10), swath)


@pytest.mark.parametrize("overlap", [-0.1, 1.0, 1.5])
def test_rejects_bad_overlap(overlap):
    with pytest.raises(ValueError, match="overlap"):
        plan_coverage(box(0, 0, 10, 10), 5.0, overlap=overlap)


@pytest.mark.parametrize(
    "poly",
    [
        Polygon([(0, 0), (10, 10), (10, 0), (0, 10)]),  # bow tie
        Polygon(),
        Polygon([(0, 0), (10, 0), (20, 0)]),  # no area
        box(0, 0, 10, 10).union(box(20, 0, 30, 10)),  # a MultiPolygon
    ],
)
def test_rejects_bad_polygons(poly):
    with pytest.raises(ValueError):
        plan_coverage(poly, 5.0)


def test_rejects_bad_hint():
    with pytest.raises(ValueError, match="start_hint"):
        plan_coverage(box(0, 0, 10, 10), 5.0, start_hint=(float("nan"), 0.0))


# ----------------------------------------------------------------------------- split_area


def assert_partition(pieces: list[Polygon], poly: Polygon, parts: int) -> None:
    assert len(pieces) == parts
    assert all(isinstance(p, Polygon) and p.is_valid and p.area > 0 for p in pieces)
    areas = np.array([p.area for p in pieces])
    assert (np.abs(areas - poly.area / parts) <= 0.02 * poly.area / parts).all()
    union = shapely.union_all(pieces)
    assert abs(union.area - poly.area) < 1e-3 * poly.area
    assert union.symmetric_difference(poly).area < 1e-3 * poly.area
    assert sum(areas) == pytest.approx(poly.area, rel=1e-3)  # no overlaps


@pytest.mark.parametrize("parts", [2, 3, 4, 7])
def test_split_rectangle_keeps_full_length_lines(parts):
    poly = affinity.rotate(box(0, 0, 1200, 300), 25, origin=(0, 0))
    pieces = split_area(poly, parts)
    assert_partition(pieces, poly, parts)
    whole = plan_coverage(poly, 10.0)
    plans = [plan_coverage(p, 10.0) for p in pieces]
    for p in plans:
        assert p.heading_deg == pytest.approx(whole.heading_deg)
    # about equal survey time: equal line-km within a few per cent
    lengths = np.array([p.length_m for p in plans])
    assert lengths.max() / lengths.min() < 1.1
    # and together the parts still cover the whole area
    covered = shapely.union_all([LineString(p.path).buffer(5.0, cap_style=2) for p in plans]).intersection(
        poly
    )
    assert covered.area / poly.area >= OWN_FRAME_MIN


@pytest.mark.parametrize("parts", [2, 3, 5])
def test_split_concave_and_holed(parts):
    for poly in (U_SHAPE, HOLED, L_SHAPE):
        pieces = split_area(poly, parts)
        assert_partition(pieces, poly, parts)


def test_split_harbour():
    area_ll, _ = leixoes_harbour()
    poly = LocalFrame.around(area_ll.exterior.coords).geom_to_xy(area_ll)
    pieces = split_area(poly, 3)
    assert_partition(pieces, poly, 3)


def test_split_one_part_is_the_polygon():
    poly = box(0, 0, 10, 10)
    assert split_area(poly, 1) == [poly]


@pytest.mark.parametrize("parts", [0, -1, 2.5, True])
def test_split_rejects_bad_counts(parts):
    with pytest.raises(ValueError, match="parts"):
        split_area(box(0, 0, 10, 10), parts)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    pts=st.lists(st.tuples(st.floats(0, 1000), st.floats(0, 1000)), min_size=3, max_size=10),
    parts=st.integers(2, 6),
)
def test_property_split_convex(pts, parts):
    poly = MultiPoint(pts).convex_hull
    assume(isinstance(poly, Polygon) and poly.area > 1000)
    assert_partition(split_area(poly, parts), poly, parts)
