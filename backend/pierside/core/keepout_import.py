"""Keep-out areas from what operators have, as the contract's `keep_out` (v1.2): `{id, reason, area}`.

- GeoJSON: a FeatureCollection, a Feature or a bare geometry. Polygons and MultiPolygons are
  read; other geometries (points, lines) are skipped and counted. A `crs` member naming another
  CRS (the 2008 GeoJSON form) is reprojected to WGS84 degrees.
- Shapefile, GeoPackage, FlatGeobuf, KML and the other vector formats GDAL reads, through pyogrio
  (which bundles GDAL; optional: without it only GeoJSON is read). Every layer is read unless
  `layers` names some; the source's CRS is reprojected to WGS84 with pyproj.
- S-57 electronic navigational charts (`.000`, updates applied by GDAL): only the object classes
  that forbid a vehicle are read (`S57_LAYERS`: land, shoreline constructions such as breakwaters
  and piers, pontoons, hulks, obstructions and wrecks given as areas, and restricted areas whose
  restriction keeps a vehicle out, `RESARE_RESTRICTIONS`); their point and line features are
  skipped and counted.

Every area gets an id unique within the import (case-insensitively, as the mission wants) and a
reason from its feature's properties (`reason`, or its kind or layer and its name, `OBJNAM` in
S-57). Coordinates are kept to 1e-7 degrees (about a centimetre); invalid rings are repaired
with shapely's `make_valid`; a ring of more than 2000 positions is simplified until it fits.
"""

from __future__ import annotations

import json
import math
import re
import unicodedata
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pydantic import ValidationError
from shapely.geometry import MultiPolygon, Polygon, box, shape
from shapely.geometry.base import BaseGeometry

from ..models.mission import KeepOutArea

MAX_AREAS = 500  # a mission's keep_out holds at most this many
MAX_RING = 2000  # positions a ring may have
MAX_PARTS = 200  # polygons a MultiPolygon may have
MAX_SPAN_DEG = 0.5  # a polygon's extent in longitude and latitude, at most
PRECISION_DEG = 1e-7

# S-57 object classes whose areas no vehicle may enter, and the reason they are given
S57_LAYERS: dict[str, str] = {
    "LNDARE": "land",
    "SLCONS": "shoreline construction",
    "PONTON": "pontoon",
    "HULKES": "hulk",
    "OBSTRN": "obstruction",
    "WRECKS": "wreck",
    "RESARE": "restricted area",
}
# RESARE's RESTRN values that keep an underwater vehicle out (S-57 Appendix A): entry
# prohibited / restricted, diving prohibited / restricted, area to be avoided
RESARE_RESTRICTIONS: dict[int, str] = {
    7: "entry prohibited",
    8: "entry restricted",
    11: "diving prohibited",
    12: "diving restricted",
    14: "area to be avoided",
}
# S-57 SLCONS's CATSLC, for a reason an operator reads
_CATSLC = {1: "breakwater", 2: "groyne", 3: "mole", 4: "pier", 5: "promenade pier", 6: "wharf",
           7: "training wall", 8: "rip rap", 9: "revetment", 10: "sea wall", 11: "landing steps",
           12: "ramp", 13: "slipway", 14: "fender", 15: "solid face wharf", 16: "open face wharf",
           17: "log ramp"}
_NAME_KEYS = ("name", "Name", "NAME", "OBJNAM", "NOBJNM", "title", "label")
_KIND_KEYS = ("kind", "Kind", "KIND", "type", "class", "category")
_GEOJSON_SUFFIXES = (".geojson", ".json")
_IDENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


class KeepOutFormatError(ValueError):
    """The file is not keep-out areas in a form this module reads; the message says what is wrong."""


@dataclass
class KeepOutImport:
    """What an import read: the areas (`KeepOutArea` dicts, ready for a mission's `keep_out`) and
    what it left out (geometry type or reason -> count)."""

    keep_out: list[dict[str, Any]] = field(default_factory=list)
    skipped: Counter[str] = field(default_factory=Counter)
    layers: list[str] = field(default_factory=list)  # the layers read (GDAL formats)

    def summary(self) -> str:
        out = f"{len(self.keep_out)} keep-out area(s)"
        if self.skipped:
            out += "; skipped " + ", ".join(f"{n} {k}" for k, n in sorted(self.skipped.items()))
        return out


# -- GeoJSON -----------------------------------------------------------------------------------
def geojson_keep_out(
    data: str | bytes | dict[str, Any], *, clip: tuple[float, float, float, float] | None = None
) -> KeepOutImport:
    """Keep-out areas of a GeoJSON document (FeatureCollection, Feature or geometry)."""
    if isinstance(data, str | bytes):
        try:
            data = json.loads(data)
        except ValueError as e:
            raise KeepOutFormatError(f"not JSON: {e}") from None
    if not isinstance(data, dict) or not isinstance(data.get("type"), str):
        raise KeepOutFormatError("not GeoJSON: expected an object with a 'type'")
    kind = data["type"]
    if kind == "FeatureCollection":
        feats = data.get("features")
        if not isinstance(feats, list):
            raise KeepOutFormatError("FeatureCollection without a 'features' list")
    elif kind == "Feature":
        feats = [data]
    elif kind in _GEOMETRY_TYPES:
        feats = [{"type": "Feature", "properties": {}, "geometry": data}]
    else:
        raise KeepOutFormatError(f"not GeoJSON: unknown type {kind!r}")
    to_wgs84 = _geojson_crs(data.get("crs"))
    builder = _Builder(clip)
    for i, f in enumerate(feats):
        where = f"features[{i}]" if kind == "FeatureCollection" else kind
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise KeepOutFormatError(f"{where}: not a Feature")
        g = f.get("geometry")
        if g is None:
            builder.skipped["feature without geometry"] += 1
            continue
        if not isinstance(g, dict) or g.get("type") not in _GEOMETRY_TYPES:
            raise KeepOutFormatError(f"{where}: geometry is not a GeoJSON geometry")
        if g["type"] not in ("Polygon", "MultiPolygon"):
            builder.skipped[g["type"]] += 1
            continue
        try:
            geom = shape(g)
        except (ValueError, TypeError, AttributeError, IndexError, shapely.errors.GEOSException) as e:
            raise KeepOutFormatError(f"{where}: {g['type']} coordinates are not valid: {e}") from None
        if to_wgs84 is not None:
            geom = to_wgs84(geom)
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            props = {}
        fid = f.get("id", props.get("id"))
        builder.add(geom, props, where=where, fid=fid)
    return builder.result()


_GEOMETRY_TYPES = ("Point", "MultiPoint", "LineString", "MultiLineString", "Polygon", "MultiPolygon",
                   "GeometryCollection")


def _geojson_crs(crs: object):
    """A reprojection to WGS84 for a GeoJSON 2008 `crs` member, or None (RFC 7946: WGS84)."""
    if crs is None:
        return None
    name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
    if not isinstance(name, str):
        raise KeepOutFormatError("GeoJSON 'crs' member without properties.name")
    if re.search(r"(CRS84|EPSG:+4326)$", name.replace("::", ":")):
        return None
    return _reprojection(name)


def _reprojection(crs: str):
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        src = CRS.from_user_input(crs)
    except CRSError as e:
        raise KeepOutFormatError(f"unknown CRS {crs[:80]!r}: {e}") from None
    if src.equals(CRS.from_epsg(4326), ignore_axis_order=True):
        return None
    t = Transformer.from_crs(src, "EPSG:4326", always_xy=True)

    def to_wgs84(g: BaseGeometry) -> BaseGeometry:
        return shapely.transform(g, lambda c: np.column_stack(t.transform(c[:, 0], c[:, 1])))

    return to_wgs84


# -- GDAL formats (pyogrio) --------------------------------------------------------------------
def have_pyogrio() -> bool:
    try:
        import pyogrio  # noqa: F401
    except ImportError:
        return False
    return True


def file_keep_out(
    path: str | Path,
    *,
    layers: list[str] | None = None,
    clip: tuple[float, float, float, float] | None = None,
) -> KeepOutImport:
    """Keep-out areas of a file: GeoJSON here, anything else (Shapefile, GeoPackage, S-57 ...)
    through pyogrio."""
    p = Path(path)
    if not p.exists():
        raise KeepOutFormatError(f"no such file: {p}")
    if p.suffix.lower() in _GEOJSON_SUFFIXES and not layers:
        try:
            text = p.read_bytes()
        except OSError as e:
            raise KeepOutFormatError(f"{p}: {e}") from None
        return geojson_keep_out(text, clip=clip)
    if not have_pyogrio():
        raise KeepOutFormatError(
            f"{p.name}: reading {p.suffix or 'this format'} needs pyogrio (pip install pyogrio); GeoJSON is read without it")
    import pyogrio
    from pyogrio.errors import DataSourceError

    try:
        available = [str(n) for n, _ in pyogrio.list_layers(str(p))]
        driver = pyogrio.read_info(str(p), layer=available[0] if available else None).get("driver", "")
    except (DataSourceError, OSError, ValueError) as e:
        raise KeepOutFormatError(f"{p.name}: not a vector file GDAL reads: {e}") from None
    s57 = driver == "S57" or p.suffix.lower() == ".000"
    builder = _Builder(clip)
    if layers:
        missing = [n for n in layers if n not in available]
        if missing:
            raise KeepOutFormatError(f"{p.name}: no layer {', '.join(missing)} (it has {', '.join(available)})")
        chosen = list(layers)
    elif s57:
        chosen = [n for n in available if n in S57_LAYERS]
    else:
        chosen = available
    for name in chosen:
        _read_layer(p, name, builder, s57=s57, several=len(available) > 1)
    builder.layers = chosen
    return builder.result()


def _read_layer(p: Path, layer: str, builder: _Builder, *, s57: bool, several: bool) -> None:
    from pyogrio import raw
    from pyogrio.errors import DataLayerError, DataSourceError

    try:
        meta, _fids, geoms, values = raw.read(str(p), layer=layer, force_2d=True)
    except (DataSourceError, DataLayerError, OSError, ValueError) as e:
        raise KeepOutFormatError(f"{p.name}, layer {layer}: {e}") from None
    if geoms is None:
        builder.skipped[f"layer {layer} without geometry"] += 1
        return
    to_wgs84 = _reprojection(meta["crs"]) if meta.get("crs") else None
    names = [str(n) for n in meta.get("fields", [])]
    for k, wkb in enumerate(geoms):
        where = f"{p.name}, layer {layer}, feature {k}"
        if wkb is None:
            builder.skipped["feature without geometry"] += 1
            continue
        try:
            geom = shapely.from_wkb(wkb)
        except shapely.errors.GEOSException as e:
            raise KeepOutFormatError(f"{where}: geometry not readable: {e}") from None
        if geom.geom_type not in ("Polygon", "MultiPolygon"):
            builder.skipped[geom.geom_type] += 1
            continue
        props = {n: _plain(values[j][k]) for j, n in enumerate(names)}
        if to_wgs84 is None and not _looks_like_degrees(geom):
            raise KeepOutFormatError(f"{where}: no CRS and coordinates are not degrees ({geom.bounds})")
        if to_wgs84 is not None:
            geom = to_wgs84(geom)
        if s57:
            reason = _s57_reason(layer, props)
            if reason is None:
                builder.skipped["RESARE without a restriction that keeps a vehicle out"] += 1
                continue
            props = {**props, "reason": reason}
        elif several:
            props.setdefault("layer", layer)
        builder.add(geom, props, where=where, fid=None, layer=layer.lower())


def _plain(v: object) -> object:
    """A field value as plain Python (numpy scalars, arrays of a list field)."""
    if hasattr(v, "tolist"):
        v = v.tolist()  # type: ignore[union-attr]
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def _codes(v: object) -> list[int]:
    """An S-57 list attribute as integers: GDAL gives a list, or a string such as '7,14' or '(2:7,14)'."""
    if v is None:
        return []
    if isinstance(v, list | tuple):
        return [int(x) for x in v if str(x).strip().isdigit()]
    s = str(v)
    s = s.split(":", 1)[1] if s.startswith("(") and ":" in s else s
    return [int(x) for x in re.findall(r"\d+", s)]


def _s57_reason(layer: str, props: dict[str, object]) -> str | None:
    what = S57_LAYERS.get(layer, layer.lower())
    if layer == "RESARE":
        found = [RESARE_RESTRICTIONS[c] for c in _codes(props.get("RESTRN")) if c in RESARE_RESTRICTIONS]
        if not found:
            return None
        what = f"restricted area: {', '.join(found)}"
    elif layer == "SLCONS":
        cats = [_CATSLC[c] for c in _codes(props.get("CATSLC")) if c in _CATSLC]
        if cats:
            what = cats[0]
    name = props.get("OBJNAM") or props.get("NOBJNM")
    return f"{what} ({name})" if name else what


def _looks_like_degrees(g: BaseGeometry) -> bool:
    minx, miny, maxx, maxy = g.bounds
    return -180 <= minx <= maxx <= 180 and -90 <= miny <= maxy <= 90


# -- building areas ----------------------------------------------------------------------------
class _Builder:
    def __init__(self, clip: tuple[float, float, float, float] | None) -> None:
        if clip is not None and (len(clip) != 4 or not (clip[0] < clip[2] and clip[1] < clip[3])):
            raise KeepOutFormatError("clip is min_lon, min_lat, max_lon, max_lat")
        self.clip = box(*clip) if clip is not None else None
        self.areas: list[dict[str, Any]] = []
        self.skipped: Counter[str] = Counter()
        self._ids: set[str] = set()
        self.layers: list[str] = []

    def add(self, geom: BaseGeometry, props: dict[str, Any], *, where: str, fid: object = None,
            layer: str | None = None) -> None:
        geom = shapely.force_2d(geom)
        if not _looks_like_degrees(geom):
            raise KeepOutFormatError(f"{where}: coordinates are not [lon, lat] degrees ({geom.bounds})")
        if self.clip is not None:
            geom = geom.intersection(self.clip)
        polys = _polygons(geom)
        if not polys:
            self.skipped["empty after clipping" if self.clip is not None else "empty polygon"] += 1
            return
        reason = _reason(props, layer)
        base = next(s for s in (_slug(str(fid)) if fid is not None else "", _slug(_name(props) or ""),
                                _slug(layer or ""), "keep-out") if s)
        # a MultiPolygon of more than MAX_PARTS polygons becomes one area per polygon
        groups = [polys] if len(polys) <= MAX_PARTS else [[p] for p in polys]
        for g in groups:
            area = g[0] if len(g) == 1 else MultiPolygon(g)
            doc = {"id": self._unique(base), "reason": reason, "area": json.loads(shapely.to_geojson(area))}
            try:
                KeepOutArea.model_validate(doc)
            except ValidationError as e:
                msg = "; ".join(f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()[:3])
                raise KeepOutFormatError(f"{where}: not a keep-out area the mission takes: {msg}") from None
            self.areas.append(doc)
            if len(self.areas) > MAX_AREAS:
                raise KeepOutFormatError(
                    f"more than {MAX_AREAS} keep-out areas: a mission takes at most {MAX_AREAS} (clip to the mission's box)")

    def _unique(self, base: str) -> str:
        base = base[:56]
        cand, n = base, 1
        while cand.lower() in self._ids:
            n += 1
            cand = f"{base}-{n}"
        self._ids.add(cand.lower())
        return cand

    def result(self) -> KeepOutImport:
        return KeepOutImport(self.areas, self.skipped, self.layers)


def _polygons(geom: BaseGeometry) -> list[Polygon]:
    """The polygons of a geometry, repaired, kept to PRECISION_DEG, rings of at most MAX_RING."""
    if geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    geom = shapely.set_precision(geom, PRECISION_DEG)
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon | MultiPolygon)]
    out: list[Polygon] = []
    for part in parts:
        for poly in getattr(part, "geoms", [part]):
            if poly.is_empty or poly.area < 1e-10:
                continue
            minx, miny, maxx, maxy = poly.bounds
            if maxx - minx > MAX_SPAN_DEG or maxy - miny > MAX_SPAN_DEG:
                raise KeepOutFormatError(
                    f"a polygon spans {maxx - minx:.2f} x {maxy - miny:.2f} degrees: at most {MAX_SPAN_DEG} "
                    "(clip to the mission's box)")
            out.extend(_fit(poly))
    return out


def _fit(poly: Polygon) -> list[Polygon]:
    """The polygon with every ring of at most MAX_RING positions (simplified, about 0.1 m at a time)."""
    tol = 1e-6
    while max([len(poly.exterior.coords)] + [len(r.coords) for r in poly.interiors]) > MAX_RING:
        poly = poly.simplify(tol, preserve_topology=True)  # type: ignore[assignment]
        tol *= 2
    poly = shapely.set_precision(poly, PRECISION_DEG)
    return [p for p in getattr(poly, "geoms", [poly]) if isinstance(p, Polygon) and not p.is_empty]


def _name(props: dict[str, Any]) -> str | None:
    for k in _NAME_KEYS:
        v = props.get(k)
        if isinstance(v, str) and v.strip():
            return v.strip()
    return None


def _reason(props: dict[str, Any], layer: str | None) -> str:
    r = props.get("reason")
    if isinstance(r, str) and r.strip():
        return r.strip()[:200]
    name = _name(props)
    kind = next((props[k].strip() for k in _KIND_KEYS if isinstance(props.get(k), str) and props[k].strip()), None)
    kind = kind or props.get("layer") or layer
    if kind and name:
        return f"{kind} ({name})"[:200]
    return str(name or kind or "keep-out area")[:200]


def _slug(text: str) -> str:
    """An identifier of a name: ASCII letters, digits and dashes ('Leça da Palmeira' -> 'leca-da-palmeira')."""
    s = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode().lower()
    s = re.sub(r"[^a-z0-9_.]+", "-", s).strip("-._")
    return s if s and _IDENT.match(s) else ""
