"""A plan -> each vehicle's ordered maneuvers, as NEPTUS hands them to DUNE.

Every maneuver names the plan step it comes from (`step` = index into `plan.steps`), so an
executive (the simulator here, a vehicle's DUNE over IMC) can report each step's actual start
and end against the plan.

The translation (NEPTUS's planner plugin, paper section IV):

- move          -> `Goto` to the step's last point at the transit depth (3 m), at the vehicle's
                   speed; a move whose path has intermediate points, or that leaves a loiter (DUNE
                   then goes back to the sample's point first, the same time every run), becomes a
                   `FollowPath` at the transit depth. A FollowPath (moves and surveys) that DUNE
                   would fly faster than its planned time (it cuts bends: `core.dune_timing`; the
                   contract lets no step be shorter than its path at the vehicle's speed) is sent
                   at the speed that makes it take that time, never below 80 % of the vehicle's. A move whose plan step has `popup_s` > 0 (the planner puts it after
                   a transit longer than 300 m unless the next action is a communicate or there is
                   none, `core.dune_timing`) ends with a surfacing `PopUp` for a GPS fix; its time is
                   part of the step. Plans made before `popup_s` existed get the same rule here.
- survey        -> `FollowPath` along the survey step's path (exactly the path the rule checker
                   verified for coverage), at the payload's altitude (`altitude_m` of the catalogue)
                   on a vehicle with an altimeter, else at a depth (`core.working_z`), the payload
                   switched on by a `SetEntityParameters` start action and off by an end action. We
                   never emit `Rows`: DUNE would re-derive the lawnmower from (bearing, width, hstep)
                   and the result could differ from the path whose coverage was checked.
- sample        -> `Loiter` (circular, 15 m radius) at the task's point, at the payload's working z
                   as for surveys (transit depth for the CTD), payload on/off as above. DUNE counts
                   a Loiter's duration from the moment it is on the circle: the Loiter's duration is
                   the step's minus its planned run-out (`loiter_join_s`). A torpedo-shaped LAUV
                   cannot hover: underwater "station keeping" is a loiter.
- communicate   -> `StationKeeping` at the surface (z = 0) at the vehicle's depot for the duration.
- a replan's hand-over (a sample of a task `held_by` this vehicle: its data is on board) -> no
                   maneuver: the step is done as the vehicle's next maneuver starts.

Payload entities: DUNE switches a payload by its entity label. `PAYLOAD_ENTITIES` holds the
labels a real LAUV's DUNE configuration gives them (etc/hardware/lctr-a6xx: Imagenex 872 and
Edgetech 2205 are both "Sidescan", Imagenex 837B "Multibeam"; "Camera" and "CTD" as on the
LAUVs that carry them); a vehicle's `entities` ({payload: label}, null for none) overrides them.
DUNE's Simulation profile (lauv-noptilus-1 -p Simulation, its EntityList) has none of these
entities (no Sidescan, Multibeam, Camera nor CTD; a "CTD Simulator" feeds simulated CTD data
and is no switch), and only warns "schedule: entity label ... not found": for a simulated
vehicle set its `entities` to null for each payload, and no switch is sent.

Timed variant (`timed=True`, the paper's "conservative plans with padded time between actions"):
every step gets `padding_s` of slack on top of its planned duration and the plan is re-timed with
those longer slots (`padded_schedule`: each vehicle's order kept; at every shared place the plan's
order of vehicles kept with the padding as a safety margin). Departures are then timed: before
every move (and before an action not reached by a move: a second communicate at the depot) a
"wait" `ScheduledGoto` to the place the vehicle is already at holds it until the step's padded
start; the move itself is a `Goto` at the planned speed. DUNE's ScheduledGoto has no speed: it
drives at distance / time left, and at its maximum speed (1.6 m/s on a LAUV) once late, so a
ScheduledGoto transit would burn more than the planned energy on a late vehicle. Holding at the
start and moving at the planned pace keeps the planned speed and energy; a vehicle late by less
than the padding is back on schedule at its next departure. `arrival_s` is in plan time (seconds
from dispatch); the IMC export adds the dispatch instant, in the vehicle's clock.

Every maneuver carries `expected_s`, the time the plan gives it (transit, PopUp, run-out plus
loiter, ...): the IMC export sizes the maneuver timeouts from it.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Literal

from ..core import dune_timing
from ..core.dune_timing import LOITER_RADIUS_M, POPUP_AFTER_M
from ..core.geo import LocalFrame, distance_m, path_length_m
from ..core.working_z import TRANSIT_DEPTH_M, ZUnits, least_water, mission_chart, step_z
from ..models.mission import Mission, SampleTask, SurveyTask, Vehicle
from ..models.plan import PlanDocument, PlanStep

# IMC PopUp.duration with FLG_WAIT_AT_SURFACE | FLG_STATION_KEEP: the time DUNE keeps station at
# the surface before it goes down again (measured: it stays the whole duration, navigation taking
# its GPS fixes meanwhile); ascent and descent come on top (`core.dune_timing.POPUP_S` is the sum)
POPUP_SURFACE_S = dune_timing.POPUP_SURFACE_S
STATION_RADIUS_M = 10.0
IMC_MAX_DURATION_S = 65535  # Loiter/StationKeeping/PopUp durations are uint16 seconds
SAME_PLACE_M = 1.0

# DUNE entity labels of the payloads on a real LAUV (the module's words say where they come
# from); a payload not listed: its name, capitalised; a vehicle's `entities` overrides them
PAYLOAD_ENTITIES: dict[str, str] = {
    "sidescan": "Sidescan",
    "multibeam": "Multibeam",
    "edgetech": "Sidescan",
    "camera": "Camera",
    "ctd": "CTD",
}

Role = Literal["step", "popup", "wait"]


@dataclass(kw_only=True)
class PayloadSetting:
    """One `SetEntityParameters`: the entity (DUNE label) and its parameters."""

    entity: str
    params: dict[str, str]


@dataclass(kw_only=True)
class Maneuver:
    man_id: str
    vehicle: str
    step: int  # index into plan.steps of the step this maneuver executes (or waits for)
    action: str  # the step's action
    task: str | None
    role: Role = "step"
    lon: float
    lat: float
    z: float
    z_units: ZUnits
    speed_mps: float
    planned_start_s: float  # the step's planned start (padded start when timed)
    planned_duration_s: float  # the step's planned duration
    expected_s: float = 0.0  # this maneuver's own share of the plan's time (timeouts are sized on it)
    payload: str | None = None
    start_settings: list[PayloadSetting] = field(default_factory=list)
    end_settings: list[PayloadSetting] = field(default_factory=list)

    @property
    def kind(self) -> str:
        return type(self).__name__

    @property
    def lonlat(self) -> tuple[float, float]:
        return (self.lon, self.lat)


@dataclass(kw_only=True)
class Goto(Maneuver):
    pass


@dataclass(kw_only=True)
class ScheduledGoto(Maneuver):
    arrival_s: float  # plan time at which to arrive (not before)
    travel_z: float = TRANSIT_DEPTH_M
    travel_z_units: ZUnits = "DEPTH"
    delayed: Literal["RESUME", "SKIP", "FAIL"] = "RESUME"


@dataclass(kw_only=True)
class FollowPath(Maneuver):
    points: list[tuple[float, float]]  # [lon, lat], first = (lon, lat), the reference point


@dataclass(kw_only=True)
class Loiter(Maneuver):
    duration_s: float
    radius_m: float = LOITER_RADIUS_M


@dataclass(kw_only=True)
class StationKeeping(Maneuver):
    duration_s: float
    radius_m: float = STATION_RADIUS_M


@dataclass(kw_only=True)
class PopUp(Maneuver):
    # DUNE's PopUp (Maneuver/Multiplexer/PopUp.hpp): with FLG_CURR_POS it surfaces where the
    # vehicle is; with only that flag it ignores `duration` and waits for a fix as long as that
    # takes (31-38 s in all, here). With FLG_WAIT_AT_SURFACE / FLG_STATION_KEEP (DUNE sets both
    # when either is set) it keeps station at the surface for `duration` and then goes down: the
    # time is the plan's, not the GPS's.
    duration_s: float = POPUP_SURFACE_S
    radius_m: float = STATION_RADIUS_M
    current_position: bool = True  # FLG_CURR_POS
    wait_at_surface: bool = True  # FLG_WAIT_AT_SURFACE | FLG_STATION_KEEP: at the surface for `duration_s`


def payload_entity(payload: str, vehicle: Vehicle | None = None) -> str | None:
    """The vehicle's entity label for the payload (None: it has none, nothing is switched)."""
    if vehicle is not None and vehicle.entities is not None and payload in vehicle.entities:
        return vehicle.entities[payload]
    return PAYLOAD_ENTITIES.get(payload, payload[:1].upper() + payload[1:])


def _payload_on(payload: str | None, vehicle: Vehicle) -> tuple[list[PayloadSetting], list[PayloadSetting]]:
    ent = payload_entity(payload, vehicle) if payload else None
    if ent is None:
        return [], []
    return ([PayloadSetting(entity=ent, params={"Active": "true"})],
            [PayloadSetting(entity=ent, params={"Active": "false"})])


def vehicle_steps(plan: PlanDocument, vehicle: str) -> list[tuple[int, PlanStep]]:
    """The vehicle's steps in execution order, with their index in `plan.steps`."""
    own = [(i, s) for i, s in enumerate(plan.steps) if s.vehicle == vehicle]
    own.sort(key=lambda x: (x[1].start_s, x[0]))
    return own


# -- padded schedule (timed variant) ------------------------------------------------------------
def _place_ids(plan: PlanDocument) -> dict[str, str]:
    """Location name -> a canonical name; names closer than 1 m are one place (as the checker)."""
    out: dict[str, str] = {}
    reps: list[str] = []
    for name, ll in plan.locations.items():
        rep = next((r for r in reps if distance_m(plan.locations[r], ll) < SAME_PLACE_M), None)
        if rep is None:
            reps.append(name)
            rep = name
        out[name] = rep
    return out


def padded_schedule(plan: PlanDocument, padding_s: float) -> dict[int, float]:
    """Step index -> start time when every step gets `padding_s` of slack.

    Difference constraints, solved by bounded longest-path relaxation (like the decoder):
    a vehicle's step starts after its previous step's padded slot (duration + padding); at a
    shared place, a vehicle arriving after another one (in the plan's order) arrives, on time,
    at least `padding_s` after the other's planned departure. No step starts before it did in
    the plan. With padding 0 this gives back the plan's own starts.
    """
    pad = max(0.0, float(padding_s))
    base = {i: float(s.start_s) for i, s in enumerate(plan.steps)}
    if pad == 0.0 or not plan.steps:
        return base
    by_vehicle: dict[str, list[int]] = defaultdict(list)
    for v in dict.fromkeys(s.vehicle for s in plan.steps):
        by_vehicle[v] = [i for i, _ in vehicle_steps(plan, v)]
    place = _place_ids(plan)
    # stays: place -> [(vehicle, arriving step or None, leaving step or None, planned arrival)]
    stays: dict[str, list[tuple[str, int | None, int | None, float]]] = defaultdict(list)
    for v, seq in by_vehicle.items():
        first = plan.steps[seq[0]]
        here, arrived, t_arr = place.get(first.from_, first.from_), None, 0.0
        for i in seq:
            s = plan.steps[i]
            if s.action in ("move", "survey"):
                stays[here].append((v, arrived, i, t_arr))
                here, arrived, t_arr = place.get(s.to, s.to), i, s.end_s
        stays[here].append((v, arrived, None, t_arr))
    edges: list[tuple[int, int]] = []  # (leave step of the earlier stay, arrive step of the later)
    for occ in stays.values():
        occ.sort(key=lambda o: (o[3], o[1] is not None))
        for (v1, _a1, leave1, _t1), (v2, arrive2, _l2, _t2) in zip(occ, occ[1:], strict=False):
            if v1 != v2 and arrive2 is not None and leave1 is not None:
                edges.append((leave1, arrive2))
    for margin in (pad, 0.0):
        start = _relax(plan, by_vehicle, edges, base, pad, margin)
        if start is not None:
            return start
    return {i: base[i] + pad * k for seq in by_vehicle.values() for k, i in enumerate(seq)}


def _relax(plan: PlanDocument, by_vehicle: dict[str, list[int]], edges: list[tuple[int, int]],
           base: dict[int, float], pad: float, margin: float) -> dict[int, float] | None:
    start = dict(base)
    incoming: dict[int, list[int]] = defaultdict(list)
    for leave, arrive in edges:
        incoming[arrive].append(leave)
    for _ in range(len(plan.steps) + 2):
        changed = False
        for seq in by_vehicle.values():
            prev_end = 0.0
            for i in seq:
                d = plan.steps[i].duration_s
                t = max(start[i], prev_end)
                for leave in incoming.get(i, ()):
                    t = max(t, start[leave] + margin - d)
                if t > start[i] + 1e-9:
                    start[i], changed = t, True
                prev_end = start[i] + d + pad
        if not changed:
            return start
    return None


# -- the translation ----------------------------------------------------------------------------
def _popup_s(step: PlanStep, path: list[tuple[float, float]], nxt: PlanStep | None, after_m: float) -> float:
    """The PopUp time planned at the end of this move; plans made before `popup_s` existed get
    the planner's rule with the threshold `after_m` (their steps do not include the time)."""
    if step.popup_s is not None:
        return float(step.popup_s)
    nxt_action = nxt.action if nxt is not None else None
    return dune_timing.POPUP_S if dune_timing.needs_popup(path_length_m(path), nxt_action, after_m) else 0.0


def vehicle_maneuvers(
    plan: PlanDocument,
    mission: Mission,
    vehicle: str,
    *,
    timed: bool = False,
    padding_s: float = 0.0,
    popup_after_m: float = POPUP_AFTER_M,
    schedule: dict[int, float] | None = None,
) -> list[Maneuver]:
    """One vehicle's maneuvers, in order. Raises KeyError for a vehicle not in the mission."""
    veh = mission.vehicle(vehicle)
    speed = float(veh.speed_mps)
    tasks = {t.id: t for t in mission.tasks}
    steps = vehicle_steps(plan, vehicle)
    if timed and schedule is None:
        schedule = padded_schedule(plan, padding_s)
    out: list[Maneuver] = []
    n = 0

    def mid(i: int, what: str) -> str:
        nonlocal n
        n += 1
        return f"{n:03d}-s{i}-{what}"

    prev_z: tuple[float, ZUnits] = (0.0, "DEPTH")
    chart = mission_chart(mission)  # where the soundings say the water is too shallow for a z
    for k, (i, s) in enumerate(steps):
        t0 = schedule[i] if (timed and schedule is not None) else float(s.start_s)
        dur = float(s.duration_s)
        common = {"vehicle": vehicle, "step": i, "action": s.action, "task": s.task,
                  "planned_start_s": t0, "planned_duration_s": dur}
        start_ll = _lonlat(plan, s.from_, s.path[0] if s.path else None)
        end_ll = _lonlat(plan, s.to, s.path[-1] if s.path else None)
        reached_by_move = k > 0 and steps[k - 1][1].action in ("move", "survey") and s.action != "move"
        if timed and not reached_by_move and t0 > 1e-6:
            # hold where the vehicle is until the step's padded start (the module's words say why)
            out.append(ScheduledGoto(man_id=mid(i, "wait"), role="wait", lon=start_ll[0], lat=start_ll[1],
                                     z=prev_z[0], z_units=prev_z[1], speed_mps=speed, arrival_s=t0,
                                     travel_z=prev_z[0], travel_z_units=prev_z[1], **common))
        if s.action == "move":
            path = [(float(p[0]), float(p[1])) for p in (s.path or [start_ll, end_ll])]
            nxt = steps[k + 1][1] if k + 1 < len(steps) else None
            popup = _popup_s(s, path, nxt, popup_after_m)
            transit = max(0.0, dur - popup)
            tz, _ = step_z(mission, veh, None, least_water(chart, path), transit=True)
            last = out[-1] if out else None
            if len(path) > 2 or isinstance(last, Loiter):
                # out of a loiter a FollowPath from the point: DUNE goes back to it first, the
                # same +12 s every time (a Goto from wherever the circle ended: -15 to +15 s)
                pace = _paced(path, speed, transit, from_loiter=isinstance(last, Loiter),
                              after_popup=isinstance(last, PopUp))
                out.append(FollowPath(man_id=mid(i, "move"), lon=path[0][0], lat=path[0][1],
                                      z=tz, z_units="DEPTH", speed_mps=pace,
                                      points=path, expected_s=transit, **common))
            else:
                out.append(Goto(man_id=mid(i, "move"), lon=end_ll[0], lat=end_ll[1], z=tz,
                                z_units="DEPTH", speed_mps=speed, expected_s=transit, **common))
            prev_z = (tz, "DEPTH")
            if popup > 0:
                out.append(PopUp(man_id=mid(i, "popup"), role="popup", lon=end_ll[0], lat=end_ll[1],
                                 z=tz, z_units="DEPTH", speed_mps=speed, expected_s=popup,
                                 **common))
        elif s.action == "survey":
            task = tasks.get(s.task or "")
            payload = task.payload if isinstance(task, SurveyTask) else None
            path = [(float(p[0]), float(p[1])) for p in (s.path or [start_ll, end_ll])]
            z, zu = step_z(mission, veh, payload, least_water(chart, path))
            on, off = _payload_on(payload, veh)
            pace = _paced(path, speed, dur, from_loiter=False, after_popup=bool(out) and isinstance(out[-1], PopUp))
            out.append(FollowPath(man_id=mid(i, "survey"), lon=path[0][0], lat=path[0][1], z=z, z_units=zu,
                                  speed_mps=pace, points=path, payload=payload, start_settings=on,
                                  end_settings=off, expected_s=dur, **common))
            prev_z = (z, zu)
        elif s.action == "sample":
            task = tasks.get(s.task or "")
            if isinstance(task, SampleTask) and task.held_by == vehicle:
                # a replan's hand-over of data already on board: nothing to do at sea (a Loiter of
                # its 1 ms would be DUNE's duration 0, "loiter until told otherwise"); the step ends
                # as the next maneuver starts
                continue
            payload = task.payload if isinstance(task, SampleTask) else None
            point = tuple(task.point) if isinstance(task, SampleTask) else start_ll
            z, zu = step_z(mission, veh, payload, least_water(chart, [point]))
            on, off = _payload_on(payload, veh)
            join = float(s.loiter_join_s or 0.0)
            chunks = _chunks(max(0.0, dur - join))
            for c, hold in enumerate(chunks):
                out.append(Loiter(man_id=mid(i, "sample"), lon=point[0], lat=point[1], z=z, z_units=zu,
                                  speed_mps=speed, duration_s=hold, payload=payload,
                                  start_settings=on if c == 0 else [],
                                  end_settings=off if c == len(chunks) - 1 else [],
                                  expected_s=hold + (join if c == 0 else 0.0), **common))
            prev_z = (z, zu)
        else:  # communicate: at the surface at the depot
            depot = tuple(veh.depot)
            for hold in _chunks(dur):
                out.append(StationKeeping(man_id=mid(i, "communicate"), lon=depot[0], lat=depot[1], z=0.0,
                                          z_units="DEPTH", speed_mps=speed, duration_s=hold, expected_s=hold,
                                          **common))
            prev_z = (0.0, "DEPTH")
    return out


def build_maneuvers(
    plan: PlanDocument,
    mission: Mission,
    *,
    timed: bool = False,
    padding_s: float = 0.0,
    popup_after_m: float = POPUP_AFTER_M,
) -> dict[str, list[Maneuver]]:
    """Every vehicle of the mission -> its maneuvers (empty for a vehicle without steps)."""
    schedule = padded_schedule(plan, padding_s) if timed else None
    return {v.id: vehicle_maneuvers(plan, mission, v.id, timed=timed, padding_s=padding_s,
                                    popup_after_m=popup_after_m, schedule=schedule)
            for v in mission.vehicles}


def _paced(path: list[tuple[float, float]], speed: float, planned_s: float, *, from_loiter: bool,
           after_popup: bool) -> float:
    """The speed at which DUNE flies this path in its planned time: the vehicle's, or a little
    less where DUNE would be early (bends cut: the plan may not be shorter than the path at the
    vehicle's speed, `core.dune_timing`)."""
    frame = LocalFrame(*path[0])
    xy = frame.to_xy_array(path).tolist()
    return dune_timing.move_time(xy, speed, from_loiter=from_loiter, after_popup=after_popup).pace(speed, planned_s)


def _chunks(duration_s: float) -> list[float]:
    if duration_s <= IMC_MAX_DURATION_S:
        return [duration_s]
    out = []
    left = duration_s
    while left > 1e-9:
        out.append(min(left, float(IMC_MAX_DURATION_S)))
        left -= out[-1]
    return out


def _lonlat(plan: PlanDocument, name: str, fallback: object) -> tuple[float, float]:
    ll = plan.locations.get(name)
    if ll is None:
        if fallback is None:
            raise KeyError(f"location {name!r} is not in the plan")
        ll = fallback  # type: ignore[assignment]
    return (float(ll[0]), float(ll[1]))  # type: ignore[index]
