"""The mission document: what the operator or a script submits (contract v1).

Validation here is the single gate for bad input: the API answers 422 from these errors and the
CLI prints them. Geometry checks that need shapely live in the validators so a mission object
that exists is always plannable in form (it may still be unsolvable in substance).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from shapely.geometry import MultiPolygon as ShapelyMultiPolygon
from shapely.geometry import Polygon as ShapelyPolygon
from shapely.validation import explain_validity

from .catalogue import BUILTIN_PAYLOADS, PayloadSpec

Identifier = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$",
        description="Letters, digits, '_', '.', '-'; starts with a letter or digit.",
    ),
]


def _check_lonlat(v: list[float] | tuple[float, ...]) -> tuple[float, float]:
    if len(v) != 2:
        raise ValueError("a position is [lon, lat]")
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise ValueError("a position is [lon, lat], two numbers")
    lon, lat = float(v[0]), float(v[1])
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise ValueError("coordinates must be finite numbers")
    if not -180.0 <= lon <= 180.0:
        raise ValueError(f"longitude {lon} is outside [-180, 180]")
    if not -85.0 <= lat <= 85.0:
        raise ValueError(f"latitude {lat} is outside [-85, 85]")
    return (lon, lat)


LonLat = Annotated[
    tuple[float, float],
    Field(description="WGS84 degrees, GeoJSON order [lon, lat]"),
]
# a position the operator gives: the schema says the ranges _check_lonlat enforces
Position = Annotated[
    tuple[Annotated[float, Field(ge=-180, le=180)], Annotated[float, Field(ge=-85, le=85)]],
    Field(description="WGS84 degrees, GeoJSON order [lon, lat]; latitude within ±85"),
]
# a payload named by a task or vehicle is one of the catalogue's, whose names are all of this form
PayloadName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_\-]*$",
                                   description="A name from the payload catalogue")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)


class Vehicle(_Strict):
    id: Identifier
    depot: Position = Field(description="Where the vehicle delivers data (communicate), [lon, lat]")
    position: Position | None = Field(None, description="Where it is now; default: the depot")
    speed_mps: float = Field(gt=0, le=10, description="Cruise speed, m/s")
    battery_wh: float = Field(ge=0, le=1_000_000, description="Energy the vehicle has now, Wh")
    move_w: float = Field(14.0, ge=0, le=100_000, description="Propulsion power while moving, W")
    payloads: list[PayloadName] = Field(default_factory=list, max_length=32)
    available: bool = Field(True, description="False keeps the vehicle out of planning")
    # additive fields (contract v1.1)
    altimeter: bool = Field(
        True,
        description=(
            "Whether the vehicle can hold an altitude above the bottom. Without one, payloads that work at "
            "an altitude (sidescan, multibeam, edgetech, camera) work at 3 m depth instead, and the plan's "
            "notes say so"
        ),
    )
    # additive field (contract v1.2: the chart)
    min_depth_m: float = Field(
        0.0, ge=0, le=1000,
        description="The least water (metres, at chart datum) this vehicle may move or survey in; 0: no limit",
    )
    entities: dict[str, str | None] | None = Field(
        None,
        max_length=32,
        description=(
            "The vehicle's own entity labels (as its IMC EntityList names them) of its payloads, "
            "{payload: label}, over the defaults (sidescan: Sidescan, multibeam: Multibeam, edgetech: "
            "Sidescan, camera: Camera, ctd: CTD); null: the vehicle has no such entity, the plan does "
            "not switch the payload"
        ),
    )

    @field_validator("depot", "position", mode="before")
    @classmethod
    def _pos(cls, v: object) -> object:
        if v is None:
            return v
        if not isinstance(v, list | tuple):
            raise ValueError("a position is [lon, lat]")
        return _check_lonlat(v)  # type: ignore[arg-type]

    @field_validator("payloads")
    @classmethod
    def _unique_payloads(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("a payload is listed twice")
        return v

    @field_validator("entities")
    @classmethod
    def _entity_labels(cls, v: dict[str, str | None] | None) -> dict[str, str | None] | None:
        for payload, label in (v or {}).items():
            if label is not None and not (0 < len(label) <= 64 and label.isprintable()):
                raise ValueError(f"entities[{payload!r}]: a label is 1 to 64 printable characters")
        return v

    @property
    def start(self) -> tuple[float, float]:
        return self.position if self.position is not None else self.depot


class PolygonGeometry(_Strict):
    type: Literal["Polygon"]
    coordinates: list[Annotated[list[Position], Field(min_length=4, max_length=2000)]] = Field(
        min_length=1, max_length=20, description="Closed linear rings (first position = last): the shell, then holes")

    @field_validator("coordinates", mode="before")
    @classmethod
    def _rings(cls, v: object) -> object:
        if not isinstance(v, list) or not v:
            raise ValueError("coordinates is a list of linear rings")
        out = []
        for ring in v:
            if not isinstance(ring, list):
                raise ValueError("each ring is a list of [lon, lat]")
            if len(ring) < 4:
                raise ValueError("a ring needs at least 4 positions (closed, 3 distinct)")
            if len(ring) > 2000:
                raise ValueError("a ring has more than 2000 positions")
            pts = []
            for p in ring:
                if not isinstance(p, list | tuple):
                    raise ValueError("each position is [lon, lat]")
                pts.append(_check_lonlat(p))
            if pts[0] != pts[-1]:
                raise ValueError("a ring must be closed (first position = last)")
            out.append(pts)
        return out

    @model_validator(mode="after")
    def _valid_shape(self) -> PolygonGeometry:
        poly = self.to_shapely()
        if not poly.is_valid:
            raise ValueError(f"polygon is not valid: {explain_validity(poly)}")
        minx, miny, maxx, maxy = poly.bounds
        if maxx - minx > 0.5 or maxy - miny > 0.5:
            raise ValueError("polygon spans more than 0.5 degrees; split it into smaller areas")
        # about 1 m² near the equator; catches collinear / zero-area rings
        if poly.area < 1e-10:
            raise ValueError("polygon is degenerate (zero area)")
        return self

    def to_shapely(self) -> ShapelyPolygon:
        shell, *holes = self.coordinates
        return ShapelyPolygon(shell, holes)


class SurveyTask(_Strict):
    id: Identifier
    type: Literal["survey"]
    payload: PayloadName
    area: PolygonGeometry


class SampleTask(_Strict):
    id: Identifier
    type: Literal["sample"]
    payload: PayloadName
    point: Position
    duration_s: float | None = Field(None, gt=0, le=86_400, description="Default: settings.sample_s")
    held_by: Identifier | None = Field(
        None,
        description=(
            "Replanning: the task's data is already on board this vehicle (gathered, not yet delivered). "
            "Only it may do the task; the replan puts the point where the vehicle is and makes the sample "
            "instantaneous, so the plan just carries the data home and communicates it."
        ),
    )

    @field_validator("point", mode="before")
    @classmethod
    def _pt(cls, v: object) -> object:
        if not isinstance(v, list | tuple):
            raise ValueError("a position is [lon, lat]")
        return _check_lonlat(v)  # type: ignore[arg-type]


Task = Annotated[SurveyTask | SampleTask, Field(discriminator="type")]


class MultiPolygonGeometry(_Strict):
    type: Literal["MultiPolygon"]
    coordinates: list[list[Annotated[list[Position], Field(min_length=4, max_length=2000)]]] = Field(
        min_length=1, max_length=200, description="Polygons, each a list of closed linear rings (shell, then holes)")

    @field_validator("coordinates", mode="before")
    @classmethod
    def _polygons(cls, v: object) -> object:
        if not isinstance(v, list) or not v:
            raise ValueError("coordinates is a list of polygons")
        return [PolygonGeometry._rings(p) for p in v]

    @model_validator(mode="after")
    def _valid_shape(self) -> MultiPolygonGeometry:
        for i, rings in enumerate(self.coordinates):
            try:
                PolygonGeometry(type="Polygon", coordinates=rings)
            except ValueError as e:  # pydantic's error names the part
                raise ValueError(f"polygon {i}: {e}") from None
        return self

    def to_shapely(self) -> ShapelyMultiPolygon:
        return ShapelyMultiPolygon([ShapelyPolygon(shell, holes) for shell, *holes in self.coordinates])


Area = Annotated[PolygonGeometry | MultiPolygonGeometry, Field(discriminator="type")]


class KeepOutArea(_Strict):
    """An area no vehicle may enter (contract v1.2): land, a breakwater, a pier, a lane, a diver's zone."""

    id: Identifier
    reason: str = Field("", max_length=200, description="Why the area is closed, in words (free text)")
    area: Area


Sounding = Annotated[
    tuple[float, float, float],
    Field(description="[lon, lat, depth_m]: metres of water at chart datum, positive down"),
]


class Depth(_Strict):
    """What the mission knows of the water's depth (contract v1.2)."""

    soundings: list[Sounding] = Field(
        default_factory=list,
        max_length=200_000,
        description=(
            "[lon, lat, depth_m] points; between them depth is linear over their Delaunay triangulation, "
            "outside their hull it is unknown"
        ),
    )
    source: str | None = Field(None, max_length=500, description="Where the soundings come from, and their licence")

    @field_validator("soundings", mode="before")
    @classmethod
    def _soundings(cls, v: object) -> object:
        if not isinstance(v, list):
            raise ValueError("soundings is a list of [lon, lat, depth_m]")
        out = []
        for i, p in enumerate(v):
            if not isinstance(p, list | tuple) or len(p) != 3:
                raise ValueError(f"soundings[{i}]: a sounding is [lon, lat, depth_m]")
            if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in p):
                raise ValueError(f"soundings[{i}]: a sounding is three numbers")
            try:
                lon, lat = _check_lonlat(p[:2])
            except ValueError as e:
                raise ValueError(f"soundings[{i}]: {e}") from None
            d = float(p[2])
            if not (math.isfinite(d) and -1000.0 <= d <= 12_000.0):
                raise ValueError(f"soundings[{i}]: depth {p[2]!r} is not a number of metres in [-1000, 12000]")
            out.append((lon, lat, d))
        return out


class Settings(_Strict):
    communicate_s: float = Field(60.0, gt=0, le=3600)
    sample_s: float = Field(60.0, gt=0, le=86_400)
    # additive field (contract v1.2)
    keep_out_margin_m: float = Field(
        10.0, ge=0, le=500,
        description="How far transits keep from keep-out areas and shallow water, metres (surveys work up to 1 m)",
    )


class Mission(_Strict):
    name: str = Field(min_length=1, max_length=200)
    # payloads before vehicles and tasks: their validators look names up in it
    payloads: dict[PayloadName, PayloadSpec] | None = Field(
        None, description="Overrides or extends the built-in payload catalogue"
    )
    vehicles: list[Vehicle] = Field(min_length=1, max_length=64)
    tasks: list[Task] = Field(default_factory=list, max_length=1000)
    settings: Settings = Field(default_factory=Settings)
    # additive fields (contract v1.2: the chart)
    keep_out: list[KeepOutArea] | None = Field(
        None, max_length=500, description="Areas no vehicle may enter, each with its reason"
    )
    depth: Depth | None = Field(None, description="The water's depth: soundings [lon, lat, depth_m]")

    @field_validator("keep_out")
    @classmethod
    def _keep_out_ids(cls, v: list[KeepOutArea] | None) -> list[KeepOutArea] | None:
        seen: set[str] = set()
        for i, z in enumerate(v or []):
            if z.id.lower() in seen:
                raise ValueError(f"keep_out[{i}].id: duplicate id {z.id!r}")
            seen.add(z.id.lower())
        return v

    @field_validator("payloads")
    @classmethod
    def _payload_names(cls, v: dict[str, PayloadSpec] | None) -> dict[str, PayloadSpec] | None:
        if v:
            for name in v:
                if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_\-]{0,63}", name):
                    raise ValueError(f"payload name {name!r} must be letters, digits, '-' or '_'")
        return v

    @field_validator("vehicles")
    @classmethod
    def _vehicles(cls, v: list[Vehicle], info: ValidationInfo) -> list[Vehicle]:
        catalogue = _catalogue(info.data.get("payloads"))
        seen: set[str] = set()
        for i, veh in enumerate(v):
            if veh.id.lower() in seen:
                raise ValueError(f"vehicles[{i}].id: duplicate id {veh.id!r} (ids are case-insensitive)")
            seen.add(veh.id.lower())
            for p in veh.payloads:
                if p not in catalogue:
                    raise ValueError(f"vehicles[{i}].payloads: {p!r} is not in the payload catalogue")
        return v

    @field_validator("tasks")
    @classmethod
    def _tasks(cls, v: list[SurveyTask | SampleTask], info: ValidationInfo) -> list[SurveyTask | SampleTask]:
        catalogue = _catalogue(info.data.get("payloads"))
        vehicle_ids = {veh.id.lower() for veh in info.data.get("vehicles") or []}
        seen = set(vehicle_ids)
        for i, t in enumerate(v):
            if t.id.lower() in seen:
                raise ValueError(
                    f"tasks[{i}].id: duplicate id {t.id!r} (ids are case-insensitive and shared with vehicles)"
                )
            seen.add(t.id.lower())
            if t.payload not in catalogue:
                raise ValueError(f"tasks[{i}].payload: {t.payload!r} is not in the payload catalogue")
            held_by = getattr(t, "held_by", None)
            if held_by is not None and held_by.lower() not in vehicle_ids:
                raise ValueError(f"tasks[{i}].held_by: {held_by!r} is not a vehicle of the mission")
        return v

    def catalogue(self) -> dict[str, PayloadSpec]:
        return _catalogue(self.payloads)

    def task(self, task_id: str) -> SurveyTask | SampleTask:
        for t in self.tasks:
            if t.id == task_id:
                return t
        raise KeyError(task_id)

    def vehicle(self, vehicle_id: str) -> Vehicle:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)


def _catalogue(extra: dict[str, PayloadSpec] | None) -> dict[str, PayloadSpec]:
    cat = dict(BUILTIN_PAYLOADS)
    if extra:
        cat.update(extra)
    return cat
