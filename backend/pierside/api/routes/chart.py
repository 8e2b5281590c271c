"""The chart for the console (contract v1.2): the depth layer, warnings before planning, the depth
under the pointer, and reading keep-out areas and depth from the files operators have.

Nothing here changes the store. The geometry runs in a thread (as tools.py does); what it makes is
kept in small LRU caches keyed on the mission's content, so the console asking again for the same
mission (a pan, a reload, the pointer moving) costs a hash and a look-up.
"""

from __future__ import annotations

import asyncio
import hashlib
import importlib.util
import json
import math
import os
import re
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
import shapely
from fastapi import APIRouter, HTTPException, Query, Request
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from shapely.errors import GEOSException
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from ...core.chart import Chart
from ...core.depth_import import DepthFormatError, dune_bathymetry, grid_soundings, xyz_soundings
from ...core.geo import LocalFrame
from ...core.keepout_import import KeepOutFormatError, file_keep_out, geojson_keep_out, have_pyogrio
from ...models.mission import Depth, KeepOutArea, Mission, Position, SampleTask, SurveyTask

router = APIRouter(prefix="/api/tools", tags=["chart"])

DEFAULT_LEVELS = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0, 50.0)
SIMPLIFY_M = 2.0  # the bands are drawn, not planned with: 2 m is below a pixel at harbour zoom
MAX_POINTS = 1000
MOSTLY = 0.5  # a survey area more than this share out of reach is warned about


# -- models ---------------------------------------------------------------------------------------
class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class _Out(BaseModel):
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)  # all sent: all required


class ChartIn(_In):
    mission: Mission
    levels: list[Annotated[float, Field(ge=-1000, le=12_000)]] | None = Field(
        None, min_length=1, max_length=40,
        description="Depths (m) the bands lie between; default 0, 2, 4, 6, 8, 10, 15, 20, 30, 50 (clipped to the data)",
    )

    @field_validator("levels")
    @classmethod
    def _sorted(cls, v: list[float] | None) -> list[float] | None:
        return sorted(set(v)) if v is not None else None


class GeoPolygon(_Out):
    type: Literal["Polygon"]
    coordinates: list[list[tuple[float, float]]] = Field(description="Linear rings of [lon, lat]: shell, then holes")


class GeoMultiPolygon(_Out):
    type: Literal["MultiPolygon"]
    coordinates: list[list[list[tuple[float, float]]]] = Field(description="Polygons, each its rings of [lon, lat]")


class DepthBand(_Out):
    from_m: float = Field(description="The band's shallow edge, metres (included)")
    to_m: float = Field(description="The band's deep edge, metres (excluded)")
    area: GeoMultiPolygon = Field(description="Where the known depth is in [from_m, to_m), simplified to about 2 m")


class ChartWarning(_Out):
    kind: Literal["keep_out", "shallow", "survey"] = Field(
        description="keep_out: a place inside a keep-out area; shallow: in water too shallow for the vehicles; "
                    "survey: an area mostly out of reach")
    task: str | None = Field(None, description="The task it is about")
    vehicle: str | None = Field(None, description="The vehicle it is about")
    area: str | None = Field(None, description="The keep-out area concerned, by id")
    at: tuple[float, float] | None = Field(None, description="Where, [lon, lat]")
    message: str = Field(description="In words an operator reads")


class ChartOut(_Out):
    known: bool = Field(description="Whether the mission knows depth anywhere (three soundings or more, not on a line)")
    hull: GeoPolygon | None = Field(description="Where depth is known (the soundings' hull); null when nowhere")
    bands: list[DepthBand] = Field(description="Depth bands between the levels, shallow first")
    min_m: float | None = Field(description="The least sounding, m")
    max_m: float | None = Field(description="The greatest sounding, m")
    source: str | None = Field(description="Where the soundings come from (the mission's depth.source)")
    soundings: int = Field(description="How many soundings the mission has")
    warnings: list[ChartWarning] = Field(
        description="What makes planning fail or leave work out: depots, positions and sample points inside "
                    "keep-out areas or in too shallow water, survey areas mostly out of reach")


class DepthIn(_In):
    mission: Mission
    points: list[Position] = Field(max_length=MAX_POINTS, description="Where to read the depth, [lon, lat]")


class DepthOut(_Out):
    depths: list[float | None] = Field(description="Depth (m) at each point, null where it is unknown")


class DepthImportOut(_Out):
    soundings: list[tuple[float, float, float]] = Field(description="[lon, lat, depth_m], for mission.depth.soundings")
    count: int
    source: str = Field(description="What the file was, for mission.depth.source")
    min_m: float
    max_m: float


class KeepOutImportOut(_Out):
    keep_out: list[KeepOutArea] = Field(description="The file's polygons as keep-out areas, for mission.keep_out")
    skipped: list[str] = Field(description="Features that are not polygons, and what was done to others, in words")


# -- caches ---------------------------------------------------------------------------------------
T = TypeVar("T")


class _Lru:
    """A few recent answers by key; the work is done outside the lock (a rare twin is harmless)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get_or_make(self, key: Hashable, make: Callable[[], T]) -> T:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = make()
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


_charts = _Lru(8)  # Chart objects (their shallow regions are cached inside them)
_layers = _Lru(8)  # the depth layer: hull and bands
_answers = _Lru(32)  # whole answers to POST /api/tools/chart


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _frame(mission: Mission) -> LocalFrame:
    # the planner's frame: the same triangulation, the same depths
    return LocalFrame.around(v.depot for v in mission.vehicles)


def _depth_key(mission: Mission) -> str:
    pts = mission.depth.soundings if mission.depth else []
    return _digest(np.asarray(pts, dtype=float).tobytes())


def _chart_key(mission: Mission, frame: LocalFrame) -> tuple:
    zones = json.dumps([z.model_dump(mode="json") for z in mission.keep_out or []], sort_keys=True)
    return (frame.lon0, frame.lat0, _depth_key(mission), _digest(zones.encode()), mission.settings.keep_out_margin_m)


def chart_of(mission: Mission) -> tuple[Chart, LocalFrame]:
    frame = _frame(mission)
    return _charts.get_or_make(_chart_key(mission, frame), lambda: Chart.of(mission, frame)), frame


def clear_caches() -> None:
    for c in (_charts, _layers, _answers):
        c.clear()


# -- geometry out ---------------------------------------------------------------------------------
def _polygons(g: BaseGeometry) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    if isinstance(g, MultiPolygon):
        return list(g.geoms)
    if hasattr(g, "geoms"):  # a collection: its polygonal parts
        return [p for part in g.geoms for p in _polygons(part)]
    return []


def _ring(coords: Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    return [(round(float(x), 7), round(float(y), 7)) for x, y, *_ in coords]


def _poly_rings(p: Polygon) -> list[list[tuple[float, float]]]:
    return [_ring(p.exterior.coords), *(_ring(r.coords) for r in p.interiors)]


def _to_multi(g: BaseGeometry, frame: LocalFrame) -> GeoMultiPolygon:
    """A band as a valid lon/lat MultiPolygon, simplified to ~2 m, slivers under a square metre left out."""
    g = shapely.make_valid(g.simplify(SIMPLIFY_M, preserve_topology=True))
    polys = [p for p in _polygons(g) if p.area > 1.0]
    if not polys:
        return GeoMultiPolygon(type="MultiPolygon", coordinates=[])
    # on the 1e-7 degree grid the coordinates are rounded to (set_precision keeps the result valid)
    ll = shapely.set_precision(frame.geom_to_lonlat(MultiPolygon(polys)), 1e-7)
    return GeoMultiPolygon(type="MultiPolygon", coordinates=[_poly_rings(p) for p in _polygons(ll)])  # type: ignore[arg-type]


# -- the depth layer --------------------------------------------------------------------------------
# The bands are drawn, not planned with: they are worked out in a frame around the soundings (not
# the depots'), so moving a depot does not make them again. Depth between soundings is linear over
# their Delaunay triangulation, as the chart's (the contract's reading).
def _edges(levels: Sequence[float], lo: float, hi: float) -> list[float]:
    """The band edges for data in [lo, hi]: the levels inside, and the levels just around it."""
    inner = [x for x in levels if lo < x < hi]
    below = [x for x in levels if x <= lo]
    above = [x for x in levels if x >= hi]
    first = below[-1] if below else lo
    last = above[0] if above else hi
    edges = [first, *inner, last]
    return edges if last > first else [first, first + 1.0]


def _clip(p: np.ndarray, z: np.ndarray, lo: float, hi: float) -> list[tuple[float, float]]:
    """The part of a triangle (corners p, depths z, linear between) where lo <= depth < hi."""
    poly = [(p[k], float(z[k])) for k in range(3)]
    for level, keep in ((lo, lambda d: d >= lo), (hi, lambda d: d < hi)):
        if not math.isfinite(level):
            continue
        out = []
        for k in range(len(poly)):
            (a, za), (b, zb) = poly[k], poly[(k + 1) % len(poly)]
            if keep(za):
                out.append((a, za))
            if keep(za) != keep(zb):
                t = (level - za) / (zb - za)
                out.append((a + t * (b - a), level))
        poly = out
        if len(poly) < 3:
            return []
    return [(float(q[0]), float(q[1])) for q, _ in poly]


def _band_region(pts: np.ndarray, z: np.ndarray, lo: float, hi: float) -> BaseGeometry:
    """Where the interpolated depth is in [lo, hi): whole triangles and clipped ones, merged."""
    zmin, zmax = z.min(axis=1), z.max(axis=1)
    whole = (zmin >= lo) & (zmax < hi)
    crossing = (zmax >= lo) & (zmin < hi) & ~whole
    pieces = list(shapely.polygons(pts[whole])) if whole.any() else []
    for k in np.flatnonzero(crossing):
        ring = _clip(pts[k], z[k], lo, hi)
        if len(ring) >= 3:
            pieces.append(Polygon(ring))
    pieces = [g for g in pieces if g.area > 1e-6]
    if not pieces:
        return shapely.Polygon()
    # neighbours share edges (their crossings computed from either side): a millimetre grid joins them
    return shapely.make_valid(shapely.union_all(pieces, grid_size=1e-3))


def _layer(soundings: np.ndarray, levels: tuple[float, ...]) -> dict[str, Any]:
    unknown = {"known": False, "hull": None, "bands": [], "min_m": None, "max_m": None}
    if len(soundings) < 3:
        return unknown
    from scipy.spatial import Delaunay, QhullError

    frame = LocalFrame(float(np.mean(soundings[:, 0])), float(np.mean(soundings[:, 1])))
    xy = frame.to_xy_array(soundings[:, :2].tolist())
    try:
        tri = Delaunay(xy)
    except QhullError:  # all on a line: no depth anywhere (as the chart has it)
        return unknown
    depth = soundings[:, 2]
    lo, hi = float(depth.min()), float(depth.max())
    edges = _edges(levels, lo, hi)
    pts, z = tri.points[tri.simplices], depth[tri.simplices]
    bands: list[DepthBand] = []
    for i, (a, b) in enumerate(zip(edges, edges[1:], strict=False)):
        # the shallowest band takes everything under it, the deepest everything over it
        region = _band_region(pts, z, -math.inf if i == 0 else a, math.inf if i == len(edges) - 2 else b)
        multi = _to_multi(region, frame) if region.area >= 1.0 else None
        if multi is not None and multi.coordinates:
            bands.append(DepthBand(from_m=round(a, 3), to_m=round(b, 3), area=multi))
    hull = shapely.MultiPoint(xy[tri.convex_hull.ravel()]).convex_hull
    hull_ll = shapely.set_precision(frame.geom_to_lonlat(hull), 1e-7)
    return {
        "known": True,
        "hull": GeoPolygon(type="Polygon", coordinates=_poly_rings(hull_ll)) if isinstance(hull_ll, Polygon) else None,  # type: ignore[arg-type]
        "bands": bands, "min_m": round(lo, 3), "max_m": round(hi, 3),
    }


# -- warnings -------------------------------------------------------------------------------------
def _zone_words(z) -> str:
    return f"keep-out area {z.id}" + (f" ({z.reason})" if z.reason else "")


def _pt(p: Sequence[float]) -> tuple[float, float]:
    return (round(float(p[0]), 7), round(float(p[1]), 7))


def warnings_of(mission: Mission, chart: Chart, frame: LocalFrame) -> list[ChartWarning]:
    out: list[ChartWarning] = []
    if chart.empty:
        return out
    fleet = [v for v in mission.vehicles if v.available]
    for v in fleet:
        places = [("depot", f"{v.id}'s depot", v.depot)]
        if v.position is not None and tuple(v.position) != tuple(v.depot):
            places.append(("position", v.id, v.position))
        for _, words, p in places:
            xy = frame.to_xy(p)
            z = chart.zone_at(xy)
            if z is not None:
                out.append(ChartWarning(kind="keep_out", vehicle=v.id, area=z.id, at=_pt(p),
                                        message=f"{words} is inside {_zone_words(z)}: planning will fail until it is moved"))
                continue
            d = chart.too_shallow(xy, v.min_depth_m)
            if d is not None:
                out.append(ChartWarning(kind="shallow", vehicle=v.id, at=_pt(p),
                                        message=f"{words} is in {d:.1f} m of water; {v.id} needs at least {v.min_depth_m:g} m"))
    for t in mission.tasks:
        capable = [v for v in fleet if t.payload in v.payloads]
        need = min((v.min_depth_m for v in capable), default=0.0)
        if isinstance(t, SampleTask):
            xy = frame.to_xy(t.point)
            z = chart.zone_at(xy)
            if z is not None:
                out.append(ChartWarning(kind="keep_out", task=t.id, area=z.id, at=_pt(t.point),
                                        message=f"{t.id} is inside {_zone_words(z)}: planning will fail until it is moved"))
                continue
            d = chart.too_shallow(xy, need) if capable else None
            if d is not None:
                out.append(ChartWarning(
                    kind="shallow", task=t.id, at=_pt(t.point),
                    message=f"{t.id} is in {d:.1f} m of water; every vehicle carrying {t.payload} needs at least {need:g} m"))
        elif isinstance(t, SurveyTask):
            area = shapely.make_valid(frame.geom_to_xy(t.area.to_shapely()))
            if area.area <= 0:
                continue
            rest, cut = chart.workable(area, need)
            lost = max(0.0, area.area - rest.area) / area.area
            if lost <= MOSTLY:
                continue
            zones = sorted(((k, a) for k, a in cut.items() if k not in ("shallow", "unknown")), key=lambda x: -x[1])
            why = []
            if zones:
                why.append("keep-out area" + ("s " if len(zones) > 1 else " ") + ", ".join(k for k, _ in zones))
            if cut.get("shallow"):
                why.append(f"water shallower than {need:g} m")
            c = t.area.to_shapely().representative_point()
            msg = (f"{t.id}: nothing of it is left to work in ({' and '.join(why)}): planning will fail"
                   if rest.area < 1.0 else
                   f"{t.id}: {lost * 100:.0f} % of the area is in {' and '.join(why)}; only the rest is surveyed")
            out.append(ChartWarning(kind="survey", task=t.id, area=zones[0][0] if zones else None,
                                    at=_pt((c.x, c.y)), message=msg))
    return out


def _answer(body: ChartIn) -> ChartOut:
    mission = body.mission
    levels = tuple(body.levels) if body.levels else DEFAULT_LEVELS
    chart, frame = chart_of(mission)
    layer = _layer_cached(mission, levels)
    depth = mission.depth
    return ChartOut(**layer, source=depth.source if depth else None,
                    soundings=len(depth.soundings) if depth else 0,
                    warnings=warnings_of(mission, chart, frame))


def _layer_cached(mission: Mission, levels: tuple[float, ...]) -> dict[str, Any]:
    pts = np.asarray(mission.depth.soundings if mission.depth else [], dtype=float).reshape(-1, 3)
    return _layers.get_or_make((_depth_key(mission), levels), lambda: _layer(pts, levels))


def _unprocessable(loc: list[str | int], msg: str) -> HTTPException:
    return HTTPException(422, detail=[{"loc": loc, "msg": msg, "type": "value_error"}])


# -- routes ---------------------------------------------------------------------------------------
@router.post("/chart", response_model=ChartOut,
             responses={422: {"description": "invalid mission or levels; the error names the field"}})
async def chart_layer(body: ChartIn) -> ChartOut:
    """The depth layer (bands between depth levels) and what the chart forbids that planning will
    meet: depots, positions and sample points in keep-out areas or too shallow water, survey areas
    mostly out of reach."""
    key = _digest(body.mission.model_dump_json().encode() + repr(body.levels).encode())
    try:
        return await asyncio.to_thread(_answers.get_or_make, key, lambda: _answer(body))
    except (ValueError, GEOSException) as e:
        raise _unprocessable(["body", "mission"], f"the chart cannot be worked out: {e}") from e


@router.post("/depth", response_model=DepthOut,
             responses={422: {"description": "invalid mission, or more than 1000 points"}})
async def depth_at(body: DepthIn) -> DepthOut:
    """The depth at each point (the mission's soundings, linear between them), null where unknown."""

    def read() -> list[float | None]:
        chart, frame = chart_of(body.mission)
        if not chart.knows_depth or not body.points:
            return [None] * len(body.points)
        d = chart.depth_at(frame.to_xy_array([list(p) for p in body.points]))
        return [round(float(x), 2) if math.isfinite(x) else None for x in d]

    try:
        return DepthOut(depths=await asyncio.to_thread(read))
    except (ValueError, GEOSException) as e:
        raise _unprocessable(["body", "mission"], f"the depth cannot be read: {e}") from e


RAW_TEXT = {"requestBody": {"required": True, "content": {
    "text/plain": {"schema": {"type": "string"}},
    "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
}}}
RAW_GEOJSON = {"requestBody": {"required": True, "content": {
    "application/geo+json": {"schema": {"type": "object", "additionalProperties": True}},
    "application/json": {"schema": {"type": "object", "additionalProperties": True}},
}}}
DEPTH_FORMATS = "dune: a DUNE bathymetry ini ([Bathymetry]); xyz: lon lat depth a line (or CSV); " \
                "grid: a GeoTIFF of elevation (needs rasterio on the server)"


def _text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _grid(raw: bytes, filename: str | None, negative_down: bool) -> list[tuple[float, float, float]]:
    name = (filename or "grid.tif").lower()
    netcdf = name.endswith((".nc", ".nc4", ".netcdf"))
    needs = "xarray" if netcdf else "rasterio"
    if importlib.util.find_spec(needs) is None:
        raise DepthFormatError(
            f"this server cannot read grids: {needs} is not installed (pip install {needs}); "
            "send the soundings as XYZ (lon lat depth a line) instead")
    suffix = os.path.splitext(name)[1] or ".tif"
    fd, path = tempfile.mkstemp(suffix=suffix, prefix="pierside-grid-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
        return grid_soundings(path, negative_down=negative_down)
    except DepthFormatError:
        raise
    except Exception as e:  # a file rasterio / xarray cannot open: the operator's file, not our fault
        raise DepthFormatError(f"not a grid this server reads: {e}") from e
    finally:
        os.unlink(path)


@router.post("/import-depth", response_model=DepthImportOut, openapi_extra=RAW_TEXT,
             responses={422: {"description": "not depth in that format; the error says where"}})
async def import_depth(
    request: Request,
    fmt: Annotated[Literal["dune", "xyz", "grid"], Query(alias="format", description=DEPTH_FORMATS)],
    filename: Annotated[str | None, Query(max_length=200, description="The file's name, for the source")] = None,
    negative_down: Annotated[bool | None, Query(
        description="Whether the file's depths are negative down (elevations); default: xyz no, grid yes")] = None,
) -> DepthImportOut:
    """Soundings `[lon, lat, depth_m]` from a depth file (the body, as it is), for a mission's `depth`."""
    raw = await request.body()
    if not raw.strip():
        raise _unprocessable(["body"], "the file is empty")

    def read() -> list[tuple[float, float, float]]:
        if fmt == "dune":
            return dune_bathymetry(_text(raw))
        if fmt == "xyz":
            return xyz_soundings(_text(raw), negative_down=bool(negative_down))
        return _grid(raw, filename, True if negative_down is None else negative_down)

    try:
        pts = await asyncio.to_thread(read)
    except DepthFormatError as e:
        raise _unprocessable(["body"], str(e)) from e
    words = {"dune": "DUNE bathymetry", "xyz": "XYZ soundings", "grid": "depth grid"}[fmt]
    source = f"{words}{f' {filename}' if filename else ''}"[:500]
    try:
        depth = Depth.model_validate({"soundings": pts, "source": source})
    except ValidationError as e:
        err = e.errors()[0]
        raise _unprocessable(["body", *err.get("loc", ())], err.get("msg", "invalid soundings")) from e
    d = [s[2] for s in depth.soundings]
    return DepthImportOut(soundings=depth.soundings, count=len(depth.soundings), source=source,
                          min_m=min(d), max_m=max(d))


# -- keep-out areas from files ---------------------------------------------------------------------
_WHERE = re.compile(r"^features\[(\d+)\]")


def _flat(o: Any) -> Any:
    """The document with every position cut to [lon, lat]: exports often carry an altitude."""
    if isinstance(o, dict):
        return {k: (_flat_coords(v) if k == "coordinates" else _flat(v)) for k, v in o.items()}
    if isinstance(o, list):
        return [_flat(x) for x in o]
    return o


def _flat_coords(c: Any) -> Any:
    if isinstance(c, list) and c and all(isinstance(x, int | float) and not isinstance(x, bool) for x in c):
        return c[:2]
    return [_flat_coords(x) for x in c] if isinstance(c, list) else c


def keep_out_from_file(raw: bytes, filename: str | None) -> KeepOutImportOut:
    """GeoJSON directly; another vector format (GeoPackage, KML, S-57 ...) through a temporary file,
    when the server has pyogrio (core/keepout_import.py)."""
    name = os.path.basename(filename or "")
    suffix = os.path.splitext(name)[1].lower()
    text = raw.lstrip()[:1]
    if suffix in ("", ".geojson", ".json") or text in (b"{", b"["):
        try:
            doc = json.loads(_text(raw))
        except ValueError as e:
            raise KeepOutFormatError(f"not JSON: {e}") from None
        got = geojson_keep_out(_flat(doc) if isinstance(doc, dict) else doc)
    else:
        if not have_pyogrio():
            raise KeepOutFormatError(
                f"this server reads {suffix} files only with pyogrio (pip install pyogrio); send GeoJSON instead")
        fd, path = tempfile.mkstemp(suffix=suffix, prefix="pierside-keep-out-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(raw)
            got = file_keep_out(path)
        finally:
            os.unlink(path)
    if not got.keep_out:
        left = f" (skipped {', '.join(f'{n} {k}' for k, n in sorted(got.skipped.items()))})" if got.skipped else ""
        raise KeepOutFormatError(f"no Polygon or MultiPolygon in the file{left}")
    return KeepOutImportOut(keep_out=[KeepOutArea.model_validate(z) for z in got.keep_out],
                            skipped=[f"{n} {k}" for k, n in sorted(got.skipped.items())])


@router.post("/import-keep-out", response_model=KeepOutImportOut, openapi_extra=RAW_GEOJSON,
             responses={422: {"description": "not polygons in a form this server reads; the error names the feature"}})
async def import_keep_out(
    request: Request,
    filename: Annotated[str | None, Query(max_length=200, description="The file's name (its suffix: the format)")] = None,
) -> KeepOutImportOut:
    """Keep-out areas from a GeoJSON FeatureCollection, Feature or geometry (the body, as it is):
    every Polygon and MultiPolygon, its id from the feature's id or name, its reason from
    `properties.reason` (or its kind and name). Other geometries are skipped and counted. With
    pyogrio on the server, other vector files too (GeoPackage, KML, S-57 charts)."""
    raw = await request.body()
    if not raw.strip():
        raise _unprocessable(["body"], "the file is empty")
    try:
        return await asyncio.to_thread(keep_out_from_file, raw, filename)
    except KeepOutFormatError as e:
        m = _WHERE.match(str(e))
        raise _unprocessable(["body", "features", int(m.group(1))] if m else ["body"], str(e)) from e
