"""What a DUNE vehicle holds on board before it starts its part: operating limits, and its plans in
its own plan database (docs/dune.md, "Limits on board and the plan database").

Limits (IMC `OperationalLimits`, kept and enforced by DUNE's Monitors.OperationalLimits): from the
vehicle's part of the plan and the mission's chart, `derive_limits` says

- max depth: the deepest it is planned to go plus DEPTH_MARGIN_M (a maneuver at an altitude goes as
  deep as the chart's deepest water along it less the altitude, plus CHART_DEPTH_MARGIN_M; where the
  chart does not know that water, no max depth is derived and the vehicle keeps the one it had:
  DUNE's stock one is the configuration's "Absolute Maximum Depth", 50 m on a LAUV);
- min altitude, only for a part that works at an altitude: half the least of its altitudes and of
  the metre a step at a depth keeps above the bottom (`core.working_z.BOTTOM_CLEARANCE_M`; DUNE
  tests min altitude at any depth over 0.3 m, transits included: measured 1.84 m above the bottom on
  a transit at 3 m);
- max speed: none is derived (see `derive_limits`): DUNE compares the 3-D speed of its
  EstimatedState (measured up to 1.97 m/s on a part planned at 1 m/s, the dives included, and up to
  6.2 m/s at the surface in its simulation's waves), so a limit from the plan stopped vehicles at
  dispatch; SPEED_MARGIN_MPS is what the plan's speeds would need at depth;
- the operating area: the rectangle, north-south (`length`) by east-west (`width`) with
  orientation 0, around every point of the part (maneuver points, path points, loiter circles),
  the vehicle's start and its lost-comms point, AREA_MARGIN_M on each side (DUNE's simulated
  navigation drifts 70-145 m along the track on a first dive: the estimate it tests jumps by that
  much at the next fix). DUNE tests it once a second of its clock.

What is not derived (max altitude, min speed, max vertical rate, and a max depth over water of
unknown depth) stays as the vehicle had it (`merge`, from the OperationalLimits it said before).
DUNE breaching one goes to ERROR at once: VehicleState last_error and the plan's PlanControl
FAILURE both say "Operational Limits: depth:1.55 > 1.50;" (measured), which is the failed part's
message in the execution.

Lost comms (DUNE's Supervisors.AUV.LostComms, off in the stock configuration): the plan
`LOST_COMMS_PLAN_ID` goes to the safe point of the chart nearest the part (`lost_comms_point`: the
vehicle's depot when the chart allows it there, else the point of its part nearest the depot that
it allows) at the surface, then keeps station there until an operator takes over (StationKeeping
of duration 0). DUNE starts it itself from wherever the vehicle is, by a straight Goto: a keep-out
area between that place and the point is not avoided.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import imcpy
import numpy as np
import shapely
from shapely.geometry import LineString

from ..core.chart import Chart
from ..core.geo import LocalFrame, distance_m
from ..core.working_z import BOTTOM_CLEARANCE_M, SAMPLE_EVERY_M
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import imc_export
from . import maneuvers as mv
from .imc_link import ImcLink

LOST_COMMS_PLAN_ID = "lost_comms"  # the stock AUV configuration's "Plan Name" (etc/auv/supervisors.ini)
LOST_COMMS_ENTITY = "Lost Comms"  # its entity label: in the EntityList only where the supervisor is enabled
DEPTH_MARGIN_M = 2.0  # measured 3.36 m at most on maneuvers at 3 m
CHART_DEPTH_MARGIN_M = 5.0  # at an altitude: the mission's chart is not DUNE's bathymetry
SPEED_MARGIN_MPS = 1.5  # measured 1.97 m/s (3-D) at most on a part at 1 m/s
SCHEDULED_GOTO_CAP_MPS = 1.6  # DUNE's LAUV maneuver speed cap (etc/auv/maneuvers.ini), a late ScheduledGoto's
AREA_MARGIN_M = 200.0
ALTITUDE_FRACTION = 0.5
LOST_COMMS_RADIUS_M = mv.STATION_RADIUS_M
STEP_DEADLINE_S = 5.0  # each exchange: DUNE answered every one within 10 ms here
ENTITY_WAIT_S = 2.0

_MASK = {name: int(v) for name, v in imcpy.OpLimitsMask.__members__.items()}
_FP32 = 1e-6  # DUNE keeps the limits as fp32: what is said back is compared at that precision
OP_LIMIT_FIELDS = ("max_depth_m", "min_altitude_m", "max_altitude_m", "min_speed_mps", "max_speed_mps",
                   "max_vrate_mps")
_IMC_FIELD = {"max_depth_m": ("MAX_DEPTH", "max_depth"), "min_altitude_m": ("MIN_ALT", "min_altitude"),
              "max_altitude_m": ("MAX_ALT", "max_altitude"), "min_speed_mps": ("MIN_SPEED", "min_speed"),
              "max_speed_mps": ("MAX_SPEED", "max_speed"), "max_vrate_mps": ("MAX_VRATE", "max_vrate")}


@dataclass(frozen=True)
class Area:
    """DUNE's operating area: a rectangle centred at (lat, lon), `length` along its orientation
    (0: north), `width` across it."""

    lat: float  # degrees
    lon: float
    orientation_deg: float
    width_m: float
    length_m: float


@dataclass(frozen=True)
class Limits:
    """Operational limits as Pierside speaks them (None: not set, the mask bit off)."""

    max_depth_m: float | None = None
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None
    min_speed_mps: float | None = None
    max_speed_mps: float | None = None
    max_vrate_mps: float | None = None
    area: Area | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers: lat/lon to 1e-7 degrees, the rest (fp32 on board) to 1e-4."""
        d = asdict(self)
        out = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in d.items() if k != "area"}
        a = d["area"]
        out["area"] = None if a is None else {k: round(v, 7 if k in ("lat", "lon") else 4) for k, v in a.items()}
        return out


def _f32(x: float, ndigits: int = 2) -> float:
    """`x` rounded, as DUNE keeps it (fp32): a derived limit is then what the vehicle can say back."""
    return float(struct.unpack("<f", struct.pack("<f", round(x, ndigits)))[0])


@dataclass
class Onboard:
    """What one vehicle is to hold before its part starts (built off the loop: see `prepare`)."""

    derived: Limits
    notes: list[str]
    lost_comms: Any  # the imcpy PlanSpecification of LOST_COMMS_PLAN_ID
    lost_comms_point: tuple[float, float]
    lost_comms_why: str
    # filled in as it is loaded
    before: Limits | None = None
    sent: Limits | None = None
    read_back: Limits | None = None
    plan_md5: str | None = None
    lost_comms_md5: str | None = None
    supervisor: bool | None = None
    steps: list[str] = field(default_factory=list)


# -- limits ------------------------------------------------------------------------------------------
def chart_of(mission: Mission) -> Chart | None:
    """The mission's chart when it has one (keep-out areas, soundings), for `prepare`."""
    if not (mission.keep_out or (mission.depth and mission.depth.soundings)):
        return None
    return Chart.of(mission, LocalFrame.around(v.depot for v in mission.vehicles))


def _points(m: mv.Maneuver) -> list[tuple[float, float]]:
    pts = [m.lonlat]
    if isinstance(m, mv.FollowPath):
        pts += [(float(p[0]), float(p[1])) for p in m.points]
    return pts


def _deepest(m: mv.Maneuver, chart: Chart | None) -> tuple[float, float] | None:
    """How deep the maneuver takes the vehicle and the margin for it: at a depth, that depth and
    DEPTH_MARGIN_M; at an altitude, the chart's deepest water along its path (every
    SAMPLE_EVERY_M) less the altitude, and CHART_DEPTH_MARGIN_M (DUNE holds the altitude over its own
    bathymetry, not the mission's soundings). None: at an altitude over water the chart does not know."""
    if m.z_units == "DEPTH":
        z = float(m.z)
        if isinstance(m, mv.ScheduledGoto) and m.travel_z_units == "DEPTH":
            z = max(z, float(m.travel_z))
        return z, DEPTH_MARGIN_M
    if chart is None or not chart.knows_depth:
        return None
    xy = [chart.frame.to_xy(p) for p in _points(m)]
    if len(xy) > 1:
        line = LineString(xy)
        n = max(2, int(line.length / SAMPLE_EVERY_M) + 1)
        pts = shapely.get_coordinates(shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n)))
    else:
        pts = np.asarray(xy)
    water = chart.depth_at(pts)
    if not np.isfinite(water).all():
        return None
    return max(0.0, float(water.max()) - float(m.z)), CHART_DEPTH_MARGIN_M


def derive_limits(mission: Mission, vehicle: str, mans: Sequence[mv.Maneuver],
                  also: Sequence[Sequence[float]] = (), chart: Chart | None = None) -> tuple[Limits, list[str]]:
    """The vehicle's operating limits for these maneuvers of its part (and the points `also` inside
    its area: where it starts, its lost-comms point), with a note of where each comes from."""
    v = mission.vehicle(vehicle)
    notes: list[str] = []
    depths = [_deepest(m, chart) for m in mans]
    max_depth: float | None = None
    if mans and all(d is not None for d in depths):
        deepest, margin = max((d for d in depths if d is not None), key=lambda d: d[0] + d[1])
        max_depth = _f32(deepest + margin)
        notes.append(f"max depth {max_depth:.1f} m: the deepest planned, {deepest:.1f} m, plus {margin:g} m")
    elif mans:
        notes.append("no max depth derived: it works at an altitude over water the chart does not know; "
                     "the vehicle keeps its own")
    alts = [float(m.z) for m in mans if m.z_units == "ALTITUDE"]
    min_alt: float | None = None
    if alts:
        min_alt = _f32(ALTITUDE_FRACTION * min(min(alts), BOTTOM_CLEARANCE_M))
        notes.append(f"min altitude {min_alt:.1f} m: half the least of its altitudes ({min(alts):g} m) and of the "
                     f"{BOTTOM_CLEARANCE_M:g} m a step at a depth keeps off the bottom")
    # No max speed: DUNE's monitor tests the 3-D speed of its estimate, which at the surface (a
    # dispatch, a PopUp) its simulation's wave motion takes to 6.2 m/s (measured); a limit from the
    # plan (fastest planned + SPEED_MARGIN_MPS, 2.5 m/s) stopped vehicles at dispatch with "maximum
    # speed: 2.6-6.1 > 2.50" in console runs on three DUNE. The vehicle keeps its own.
    speeds = [float(m.speed_mps) for m in mans if not isinstance(m, mv.ScheduledGoto)]
    if any(isinstance(m, mv.ScheduledGoto) for m in mans):
        speeds.append(SCHEDULED_GOTO_CAP_MPS)
    fastest = max(speeds) if speeds else float(v.speed_mps)
    max_speed = None
    notes.append(f"no max speed (fastest planned {fastest:g} m/s): DUNE tests the 3-D speed of its estimate, up to "
                 "6.2 m/s at the surface in its simulation's waves; the vehicle keeps its own")
    pts: list[tuple[float, float]] = [(float(p[0]), float(p[1])) for p in also]
    radius = 0.0
    for m in mans:
        pts += _points(m)
        if isinstance(m, mv.Loiter | mv.StationKeeping | mv.PopUp):
            radius = max(radius, float(m.radius_m))
    area = _area(pts, AREA_MARGIN_M + radius) if pts else None
    if area is not None:
        notes.append(f"operating area {area.length_m:.0f} m north-south by {area.width_m:.0f} m east-west: the part, "
                     f"its start and its lost-comms point, {AREA_MARGIN_M + radius:g} m around")
    return Limits(max_depth_m=max_depth, min_altitude_m=min_alt, max_speed_mps=max_speed, area=area), notes


def _area(points: Sequence[tuple[float, float]], margin_m: float) -> Area:
    frame = LocalFrame.around(points)
    xy = frame.to_xy_array(list(points))
    (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    lon, lat = frame.to_lonlat(((x0 + x1) / 2, (y0 + y1) / 2))
    return Area(lat=round(lat, 7), lon=round(lon, 7), orientation_deg=0.0, width_m=_f32(float(x1 - x0) + 2 * margin_m, 1),
                length_m=_f32(float(y1 - y0) + 2 * margin_m, 1))


def merge(derived: Limits, before: Limits | None) -> Limits:
    """The limits to send: the derived ones, and where nothing was derived what the vehicle had."""
    if before is None:
        return derived
    return replace(derived, **{k: getattr(before, k) for k in (*OP_LIMIT_FIELDS, "area")
                               if getattr(derived, k) is None and getattr(before, k) is not None})


def to_message(limits: Limits) -> Any:
    """The imcpy OperationalLimits of `limits`."""
    msg = imcpy.OperationalLimits()
    mask = 0
    for name, (bit, attr) in _IMC_FIELD.items():
        value = getattr(limits, name)
        if value is not None:
            mask |= _MASK[bit]
            setattr(msg, attr, float(value))
    if limits.area is not None:
        a = limits.area
        mask |= _MASK["AREA"]
        msg.lat, msg.lon = math.radians(a.lat), math.radians(a.lon)
        msg.orientation = math.radians(a.orientation_deg)
        msg.width, msg.length = float(a.width_m), float(a.length_m)
    msg.mask = mask
    return msg


def from_message(d: dict[str, Any]) -> Limits:
    """Limits from the link's decoded OperationalLimits (`imc_link._to_dict`)."""
    mask = int(d["mask"])
    values = {name: float(d[attr]) if mask & _MASK[bit] else None for name, (bit, attr) in _IMC_FIELD.items()}
    area = None
    if mask & _MASK["AREA"]:
        area = Area(lat=math.degrees(d["lat"]), lon=math.degrees(d["lon"]),
                    orientation_deg=math.degrees(d["orientation"]), width_m=float(d["width"]),
                    length_m=float(d["length"]))
    return Limits(**values, area=area)


def differences(a: Limits, b: Limits) -> list[str]:
    """What differs between two sets of limits, at the fp32 precision DUNE keeps them in."""
    def same(x: float | None, y: float | None, tol: float = _FP32) -> bool:
        if x is None or y is None:
            return x is y
        return math.isclose(x, y, rel_tol=tol, abs_tol=tol)

    out = [f"{k}: {getattr(a, k)} != {getattr(b, k)}" for k in OP_LIMIT_FIELDS if not same(getattr(a, k), getattr(b, k))]
    if (a.area is None) != (b.area is None):
        out.append(f"area: {a.area} != {b.area}")
    elif a.area is not None and b.area is not None:
        for k in ("lat", "lon", "orientation_deg", "width_m", "length_m"):
            if not same(getattr(a.area, k), getattr(b.area, k), 1e-9 if k in ("lat", "lon") else _FP32):
                out.append(f"area.{k}: {getattr(a.area, k)} != {getattr(b.area, k)}")
    return out


def describe(limits: Limits) -> str:
    """The limits in words, for the operator."""
    parts = []
    if limits.max_depth_m is not None:
        parts.append(f"max depth {limits.max_depth_m:.1f} m")
    if limits.min_altitude_m is not None:
        parts.append(f"min altitude {limits.min_altitude_m:.1f} m")
    if limits.max_altitude_m is not None:
        parts.append(f"max altitude {limits.max_altitude_m:.1f} m")
    if limits.min_speed_mps is not None:
        parts.append(f"min speed {limits.min_speed_mps:.2f} m/s")
    if limits.max_speed_mps is not None:
        parts.append(f"max speed {limits.max_speed_mps:.2f} m/s")
    if limits.max_vrate_mps is not None:
        parts.append(f"max vertical rate {limits.max_vrate_mps:.2f} m/s")
    if limits.area is not None:
        a = limits.area
        parts.append(f"area {a.length_m:.0f} x {a.width_m:.0f} m around [{a.lon:.6f}, {a.lat:.6f}]")
    return ", ".join(parts) or "none"


# -- lost comms --------------------------------------------------------------------------------------
def lost_comms_point(mission: Mission, vehicle: str, mans: Sequence[mv.Maneuver],
                     chart: Chart | None = None) -> tuple[tuple[float, float], str]:
    """The safe point of the chart nearest the vehicle's part: its depot when the chart allows the
    vehicle there (no keep-out area, water at least its min_depth_m), else the allowed point of its
    part nearest the depot; (point [lon, lat], why in words)."""
    v = mission.vehicle(vehicle)
    depot = (float(v.depot[0]), float(v.depot[1]))

    def allowed(p: tuple[float, float]) -> bool:
        if chart is None:
            return True
        xy = chart.frame.to_xy(p)
        return chart.zone_at(xy) is None and chart.too_shallow(xy, float(v.min_depth_m)) is None

    if allowed(depot):
        return depot, "its depot"
    candidates = [p for m in mans for p in _points(m) if allowed(p)]
    if candidates:
        best = min(candidates, key=lambda p: distance_m(p, depot))
        return best, f"the point of its part nearest its depot ({distance_m(best, depot):.0f} m from it) the chart allows"
    return depot, "its depot (no point of its part is allowed by the chart either)"


def lost_comms_specification(mission: Mission, vehicle: str, point: tuple[float, float], why: str,
                             plan_id: str, area: Area | None) -> Any:
    """The imcpy PlanSpecification of LOST_COMMS_PLAN_ID: a Goto to `point` at the surface at the
    vehicle's speed, then StationKeeping there (duration 0: until an operator takes over)."""
    v = mission.vehicle(vehicle)
    lat, lon = math.radians(point[1]), math.radians(point[0])
    reach = math.hypot(area.width_m, area.length_m) if area is not None else 2 * AREA_MARGIN_M
    goto = imcpy.Goto()
    goto.lat, goto.lon, goto.z, goto.z_units = lat, lon, 0.0, imcpy.ZUnits.DEPTH
    goto.speed, goto.speed_units = float(v.speed_mps), imcpy.SpeedUnits.METERS_PS
    goto.yaw = imc_export.YAW_DONT_CARE
    goto.timeout = imc_export.timeout_s(reach / float(v.speed_mps))
    goto.custom = "pierside=lost_comms"
    keep = imcpy.StationKeeping()
    keep.lat, keep.lon, keep.z, keep.z_units = lat, lon, 0.0, imcpy.ZUnits.DEPTH
    keep.speed, keep.speed_units = float(v.speed_mps), imcpy.SpeedUnits.METERS_PS
    keep.radius, keep.duration = float(LOST_COMMS_RADIUS_M), 0
    keep.custom = "pierside=lost_comms"
    spec = imcpy.PlanSpecification()
    spec.plan_id = LOST_COMMS_PLAN_ID
    spec.description = (f"Pierside lost comms for {vehicle} (plan {plan_id}): to {why} at the surface, then keep "
                        "station")
    spec.vnamespace = "pierside"
    for mid, data in (("lc1-goto", goto), ("lc2-station", keep)):
        pm = imcpy.PlanManeuver()
        pm.maneuver_id = mid
        pm.data = data
        spec.maneuvers.append(pm)
    tr = imcpy.PlanTransition()
    tr.source_man, tr.dest_man, tr.conditions = "lc1-goto", "lc2-station", "ManeuverIsDone"
    spec.transitions.append(tr)
    spec.start_man_id = "lc1-goto"
    return spec


def prepare(plan: PlanDocument, mission: Mission, vehicle: str, mans: Sequence[mv.Maneuver],
            position: Sequence[float] | None = None, chart: Chart | None = None) -> Onboard:
    """What the vehicle is to hold for its part (blocking: reading the chart may take a moment; call it
    off the loop): its derived limits and its lost-comms plan. `chart`: `chart_of(mission)`, built once
    for every vehicle of a dispatch."""
    v = mission.vehicle(vehicle)
    point, why = lost_comms_point(mission, vehicle, mans, chart)
    also = [v.start, point, *([position] if position is not None else [])]
    derived, notes = derive_limits(mission, vehicle, mans, also, chart)
    spec = lost_comms_specification(mission, vehicle, point, why, imc_export.plan_id_for(plan, vehicle),
                                    derived.area)
    return Onboard(derived=derived, notes=notes, lost_comms=spec, lost_comms_point=point, lost_comms_why=why)


def fields_of(spec: Any) -> bytes:
    """A PlanSpecification's serialized fields: what DUNE's PlanDB stores and hashes (md5)."""
    return bytes(spec.serialize_fields())


# -- loading it on board ------------------------------------------------------------------------------
async def load(link: ImcLink, system: str, spec: Any, ob: Onboard, *, deadline_s: float | None = None) -> str | None:
    """Put on board the vehicle `system`: its operational limits (read what it had, send them, read
    them back), its part `spec` and, where its lost-comms supervisor is on, `ob.lost_comms` in its plan
    database (PlanDB SET, each read back with a GET). Nothing is started here. None when it all held;
    else the step that failed and why, in words ("plan database SET x: no PlanDB answer ..."). Each
    exchange waits up to `deadline_s` (default STEP_DEADLINE_S)."""
    deadline_s = STEP_DEADLINE_S if deadline_s is None else deadline_s
    res = await link.read_limits(system, deadline_s=deadline_s)
    if not res.ok or res.data is None:
        return f"operational limits (GetOperationalLimits): {res.info}"
    ob.before = from_message(res.data)
    ob.sent = merge(ob.derived, ob.before)
    res = await link.set_limits(system, to_message(ob.sent), deadline_s=deadline_s)
    if res.data is not None:
        ob.read_back = from_message(res.data)
    if not res.ok:
        said = f"; it says {describe(ob.read_back)}" if ob.read_back is not None else ""
        return f"operational limits: {res.info}{said}"
    ob.steps.append(f"limits read back: {describe(ob.read_back or ob.sent)}")
    ob.plan_md5, err = await _store(link, system, spec, deadline_s)
    if err is not None:
        return err
    s = link.system_named(system)
    if s is not None and s.entities is None:
        link.query_entities(s)
        end = time.monotonic() + ENTITY_WAIT_S
        while s.entities is None and time.monotonic() < end:
            await asyncio.sleep(0.1)
    ob.supervisor = (LOST_COMMS_ENTITY in s.entities) if s is not None and s.entities is not None else None
    if ob.supervisor is False:
        ob.steps.append(f"its lost-comms supervisor is off (no '{LOST_COMMS_ENTITY}' entity): no "
                        f"{LOST_COMMS_PLAN_ID} plan stored")
        return None
    ob.lost_comms_md5, err = await _store(link, system, ob.lost_comms, deadline_s)
    if err is not None:
        return err
    ob.steps.append(f"{LOST_COMMS_PLAN_ID} stored and read back" + (
        "" if ob.supervisor else " (its EntityList was not heard: whether its lost-comms supervisor is on is not known)"))
    return None


async def _store(link: ImcLink, system: str, spec: Any, deadline_s: float) -> tuple[str | None, str | None]:
    """PlanDB SET of `spec`, then GET of it: (the md5 of what it stored, None), or (None, the step
    and why it is not held as sent)."""
    want = fields_of(spec)
    md5 = hashlib.md5(want).hexdigest()
    res = await link.plan_db(system, "SET", spec.plan_id, spec, deadline_s=deadline_s)
    if not res.ok:
        return None, f"plan database SET {spec.plan_id}: {res.info}"
    said = res.data.get("md5") if res.data is not None else None
    if said is not None and said != md5:
        return None, f"plan database SET {spec.plan_id}: it stored a plan of md5 {said}, not {md5}"
    res = await link.plan_db(system, "GET", spec.plan_id, deadline_s=deadline_s)
    if not res.ok:
        return None, f"plan database GET {spec.plan_id}: {res.info}"
    got = res.data.get("spec_fields") if res.data is not None else None
    if got != want:
        return None, f"plan database GET {spec.plan_id}: the plan read back differs from the one sent"
    return md5, None


def summary(ob: Onboard, plan_id: str) -> str:
    """The vehicle's notice: what it holds, in words."""
    lc = (f"; {LOST_COMMS_PLAN_ID} to {ob.lost_comms_why} [{ob.lost_comms_point[0]:.6f}, "
          f"{ob.lost_comms_point[1]:.6f}]" if ob.lost_comms_md5 else "")
    return (f"limits read back: {describe(ob.read_back or ob.sent or ob.derived)}; {plan_id} in its plan database"
            f"{lc}")


def view(ob: Onboard, plan_id: str) -> dict[str, Any]:
    """The `VehicleOnboard` document (models.execution) of what the vehicle holds."""
    return {"plan_id": plan_id, "plan_md5": ob.plan_md5,
            "limits_derived": ob.derived.to_dict(), "limits_sent": ob.sent.to_dict() if ob.sent else None,
            "limits_read_back": ob.read_back.to_dict() if ob.read_back else None,
            "limits_before": ob.before.to_dict() if ob.before else None,
            "lost_comms_plan_id": LOST_COMMS_PLAN_ID if ob.lost_comms_md5 else None,
            "lost_comms_md5": ob.lost_comms_md5,
            "lost_comms_point": list(ob.lost_comms_point) if ob.lost_comms_md5 else None,
            "lost_comms_supervisor": ob.supervisor, "notes": [*ob.notes, *ob.steps]}
