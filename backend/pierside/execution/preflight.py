"""The pre-flight check of a dispatch to real vehicles: per bound vehicle, from the plan and the
vehicle's own IMC messages (what the link heard), each item pass / warn / fail with its figure.

| item | pass | warn | fail |
|---|---|---|---|
| heard | last datagram <= HEARD_PASS_S ago | up to HEARD_FAIL_S | later, or never |
| op_mode | VehicleState SERVICE | | any other mode (ERROR, MANEUVER, EXTERNAL, BOOT, ...), or none heard |
| plan | PlanControlState READY | BLOCKED (its supervisor is not ready for a plan) | INITIALIZING / EXECUTING a plan |
| gps | GpsFix with a valid position within GPS_FRESH_S | fewer than GPS_MIN_SATELLITES, or HDOP over GPS_MAX_HDOP | no GpsFix, an old one, or no valid position |
| fuel | FuelLevel covers the part and leaves FUEL_RESERVE of the battery | less than the reserve left after the part, or confidence under FUEL_MIN_CONFIDENCE, or an old FuelLevel | not enough for the part |
| entities | every payload entity the part switches is in its EntityList (or it switches none) | a label missing (DUNE then only warns and runs the maneuver without the payload), or no EntityList | |
| position | within POSITION_WARN_M of the part's start | up to POSITION_FAIL_M | farther, or no position |
| clock | its timestamps within CLOCK_WARN_S of our clock | farther | |
| chart | its paths clear of every keep-out area and of water shallower than its min_depth_m, with the least water found | | a path into a keep-out area or too shallow water, a depot or position inside one |

`fuel` is `not_reported` where the vehicle sends no FuelLevel (DUNE's simulation sends none):
said, neither a warning nor a fail. FuelLevel is read as a percentage of the mission's
`battery_wh`, as the execution reads it for the vehicle's battery. `clock`: a clock whose rate
is not ours (a simulated DUNE's runs at its `--mult`, measured 9.999 at x10) is a simulation's
time: it passes, with its rate and offset said, since every time of an execution on real
vehicles is taken from the vehicle's own clock; a clock at our rate farther than CLOCK_WARN_S
from ours (a vehicle whose clock is not set) is a warning.

`chart` is `not_reported` where Pierside does not know: a mission without a chart, without depth
data, or paths partly outside the soundings (how far is said). It is the same reading of the chart
as the rule checker's (`core.checker.parts_water`), against the mission the plan is dispatched
under (its chart may have changed since planning).

A `fail` refuses the dispatch (409 naming the vehicle and the item); a `warn` needs the operator's
confirmation (`confirm_warnings` and `confirmed_by`), recorded in the execution's events.
"""

from __future__ import annotations

import asyncio
import time
from datetime import UTC, datetime

from ..core.checker import DEPTH_STEP_M, PartWater, parts_water
from ..core.geo import distance_m
from ..models.execution import PreflightItem, PreflightReport, PreflightStatus, PreflightVehicle
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import maneuvers as mv
from .fleet import BindingError, FleetOptions
from .imc_link import ImcLink, ImcSystemState

HEARD_PASS_S = 3.0
HEARD_FAIL_S = 10.0  # as an execution's contact lost
GPS_FRESH_S = 10.0  # as heard: DUNE sends 10 fixes a second at the surface
GPS_MIN_SATELLITES = 6
GPS_MAX_HDOP = 3.0
FUEL_RESERVE = 0.20  # of the battery, left after the part
FUEL_MIN_CONFIDENCE = 50.0
FUEL_FRESH_S = 60.0
POSITION_WARN_M = 50.0
POSITION_FAIL_M = 500.0
CLOCK_WARN_S = 3.0
CLOCK_RATE_TOLERANCE = 0.02  # a clock within 2 % of our rate is a real-time one
ENTITY_WAIT_S = 2.0
_RANK: dict[PreflightStatus, int] = {"not_reported": 0, "pass": 0, "warn": 1, "fail": 2}


class PreflightError(Exception):
    """The dispatch is refused by its pre-flight check: a fail, or warnings not confirmed."""

    def __init__(self, report: PreflightReport) -> None:
        self.report = report
        if report.failures:
            msg = "pre-flight check failed: " + "; ".join(report.failures)
        else:
            msg = ("pre-flight warnings need the operator's confirmation (confirm_warnings: true and "
                   "confirmed_by): " + "; ".join(report.warnings))
        super().__init__(msg)

    @property
    def failed(self) -> bool:
        return bool(self.report.failures)


def _item(item: str, status: PreflightStatus, message: str, value: float | None = None, unit: str | None = None,
          limit: float | None = None) -> PreflightItem:
    return PreflightItem(item=item, status=status, message=message,  # type: ignore[arg-type]
                         value=None if value is None else round(float(value), 3), unit=unit,
                         limit=None if limit is None else round(float(limit), 3))


def busy_vehicles(plan: PlanDocument) -> list[str]:
    return sorted({s.vehicle for s in plan.steps})


def check_bindings(plan: PlanDocument, mission: Mission, bindings: dict[str, str]) -> None:
    """BindingError (422) for bindings that cannot be checked: a vehicle not in the mission, two plan
    vehicles on one system, a plan vehicle with steps left unbound."""
    ids = {v.id for v in mission.vehicles}
    seen: dict[str, str] = {}
    for vid, sysname in bindings.items():
        if vid not in ids:
            raise BindingError(vid, f"{vid} is not a vehicle of the mission", conflict=False)
        if not isinstance(sysname, str) or not sysname:
            raise BindingError(vid, f"{vid} is bound to no system", conflict=False)
        if sysname in seen:
            raise BindingError(vid, f"{vid} and {seen[sysname]} are both bound to {sysname}", conflict=False)
        seen[sysname] = vid
    for vid in busy_vehicles(plan):
        if vid not in bindings:
            raise BindingError(vid, f"plan vehicle {vid} is not bound to an IMC system", conflict=False)


def part_labels(plan: PlanDocument, mission: Mission, vehicle: str, *, timed: bool = False,
                padding_s: float = 0.0) -> list[str]:
    """The payload entity labels the vehicle's part switches (SetEntityParameters)."""
    schedule = mv.padded_schedule(plan, padding_s) if timed else None
    mans = mv.vehicle_maneuvers(plan, mission, vehicle, timed=timed, padding_s=padding_s, schedule=schedule)
    return sorted({st.entity for m in mans for st in (*m.start_settings, *m.end_settings)})


def part_start(plan: PlanDocument, mission: Mission, vehicle: str) -> tuple[float, float]:
    """Where the vehicle's part starts: its first step's `from`, else its mission start."""
    steps = mv.vehicle_steps(plan, vehicle)
    if steps and steps[0][1].from_ in plan.locations:
        lon, lat = plan.locations[steps[0][1].from_]
        return (float(lon), float(lat))
    lon, lat = mission.vehicle(vehicle).start
    return (float(lon), float(lat))


def _heard(s: ImcSystemState, now: float) -> PreflightItem:
    ago = s.last_heard_s(now)
    if ago <= HEARD_PASS_S:
        return _item("heard", "pass", f"heard {ago:.1f} s ago", ago, "s", HEARD_PASS_S)
    if ago <= HEARD_FAIL_S:
        return _item("heard", "warn", f"last heard {ago:.1f} s ago (more than {HEARD_PASS_S:g} s)", ago, "s",
                     HEARD_PASS_S)
    return _item("heard", "fail", f"not heard for {ago:.0f} s (more than {HEARD_FAIL_S:g} s)", ago, "s", HEARD_FAIL_S)


def _op_mode(s: ImcSystemState) -> PreflightItem:
    if s.op_mode is None:
        return _item("op_mode", "fail", "no VehicleState heard: its mode is not known")
    if s.op_mode == "SERVICE":
        return _item("op_mode", "pass", "SERVICE")
    err = f" (last error: {s.last_error})" if s.last_error else ""
    return _item("op_mode", "fail", f"{s.op_mode}, not SERVICE{err}")


def _plan(s: ImcSystemState) -> PreflightItem:
    p = s.plan
    last = f"; last plan {p.plan_id} ended {p.last_outcome}" if p.plan_id else ""
    if p.state in ("INITIALIZING", "EXECUTING"):
        return _item("plan", "fail", f"{p.state} plan {p.plan_id or '(unnamed)'}" + (f" at {p.man_id}" if p.man_id else ""))
    if p.state == "READY":
        return _item("plan", "pass", f"no plan running (READY{last})")
    return _item("plan", "warn", f"no plan running, but its plan supervisor is {p.state} (not ready for a plan{last})")


def _gps(s: ImcSystemState, now: float) -> PreflightItem:
    g = s.gps
    if g is None:
        return _item("gps", "fail", "no GpsFix heard")
    age = now - g.received
    if age > GPS_FRESH_S:
        return _item("gps", "fail", f"last GpsFix {age:.0f} s ago", age, "s", GPS_FRESH_S)
    if not g.valid_pos:
        return _item("gps", "fail", f"no valid position in its GpsFix (validity 0x{g.validity:04x}, "
                                    f"{g.satellites} satellites, {g.fix_type})", g.satellites, "satellites",
                     GPS_MIN_SATELLITES)
    hdop = f", HDOP {g.hdop:g}" if g.hdop is not None else ""
    words = f"valid fix: {g.fix_type}, {g.satellites} satellites{hdop}"
    if g.satellites < GPS_MIN_SATELLITES:
        return _item("gps", "warn", f"{words} (fewer than {GPS_MIN_SATELLITES})", g.satellites, "satellites",
                     GPS_MIN_SATELLITES)
    if g.hdop is not None and g.hdop > GPS_MAX_HDOP:
        return _item("gps", "warn", f"{words} (HDOP over {GPS_MAX_HDOP:g})", g.hdop, "HDOP", GPS_MAX_HDOP)
    return _item("gps", "pass", words, g.satellites, "satellites", GPS_MIN_SATELLITES)


def _fuel(s: ImcSystemState, need_wh: float, battery_wh: float, now: float) -> PreflightItem:
    if s.fuel_pct is None:
        return _item("fuel", "not_reported", f"not reported (no FuelLevel); the part needs {need_wh:.1f} Wh of "
                                             f"the mission's {battery_wh:g} Wh")
    have = battery_wh * s.fuel_pct / 100.0
    left = have - need_wh
    left_pct = 100.0 * left / battery_wh if battery_wh > 0 else 0.0
    words = (f"{s.fuel_pct:g} % = {have:.1f} Wh of {battery_wh:g} Wh; the part needs {need_wh:.1f} Wh, "
             f"{left:.1f} Wh ({left_pct:.0f} %) left after it")
    if left < 0:
        return _item("fuel", "fail", f"{words}: not enough for its part", s.fuel_pct, "percent",
                     100.0 * need_wh / battery_wh if battery_wh > 0 else None)
    limit = 100.0 * (need_wh + FUEL_RESERVE * battery_wh) / battery_wh if battery_wh > 0 else None
    if left < FUEL_RESERVE * battery_wh:
        return _item("fuel", "warn", f"{words}: less than the {FUEL_RESERVE:.0%} reserve", s.fuel_pct, "percent", limit)
    if s.fuel_confidence is not None and s.fuel_confidence < FUEL_MIN_CONFIDENCE:
        return _item("fuel", "warn", f"{words}; its confidence is {s.fuel_confidence:g} % (under "
                                     f"{FUEL_MIN_CONFIDENCE:g} %)", s.fuel_pct, "percent", limit)
    age = now - s.fuel_at if s.fuel_at is not None else 0.0
    if age > FUEL_FRESH_S:
        return _item("fuel", "warn", f"{words}; its last FuelLevel is {age:.0f} s old", s.fuel_pct, "percent", limit)
    return _item("fuel", "pass", words, s.fuel_pct, "percent", limit)


def _entities(s: ImcSystemState, labels: list[str]) -> PreflightItem:
    if not labels:
        return _item("entities", "pass", "its part switches no payload entity", 0, "missing")
    if s.entities is None:
        return _item("entities", "warn", f"it did not say its entities (EntityList): {', '.join(labels)} could "
                                         "not be checked")
    missing = [x for x in labels if x not in s.entities]
    if missing:
        return _item("entities", "warn", f"no entity {', '.join(missing)} in its EntityList: its part switches "
                                         f"{', '.join(labels)}; DUNE only warns 'entity label not found' and runs "
                                         "the maneuvers without that payload", len(missing), "missing", 0)
    return _item("entities", "pass", f"switches {', '.join(labels)}: all in its EntityList", 0, "missing", 0)


def _position(s: ImcSystemState, start: tuple[float, float]) -> PreflightItem:
    if s.position is None:
        return _item("position", "fail", "no position heard (EstimatedState)")
    d = distance_m(s.position, start)
    where = f"[{s.position[0]:.6f}, {s.position[1]:.6f}]"
    words = f"{d:.0f} m from its part's start [{start[0]:.6f}, {start[1]:.6f}] (at {where})"
    if d <= POSITION_WARN_M:
        return _item("position", "pass", words, d, "m", POSITION_WARN_M)
    if d <= POSITION_FAIL_M:
        return _item("position", "warn", f"{words}: more than {POSITION_WARN_M:g} m", d, "m", POSITION_WARN_M)
    return _item("position", "fail", f"{words}: more than {POSITION_FAIL_M:g} m, the plan does not start there",
                 d, "m", POSITION_FAIL_M)


def _clock(s: ImcSystemState) -> PreflightItem:
    off, rate = s.clock_offset_s, s.clock_rate
    if off is None:
        return _item("clock", "not_reported", "no timestamp heard")
    if rate is not None and abs(rate - 1.0) > CLOCK_RATE_TOLERANCE:
        return _item("clock", "pass", f"a simulation's clock: it runs x{rate:.2f} ours (offset {off:+.1f} s now); "
                                      "this execution is timed by the vehicle's own clock", rate, "x")
    words = f"{off:+.2f} s from ours" + ("" if rate is not None else " (its rate not measured yet)")
    if abs(off) <= CLOCK_WARN_S:
        return _item("clock", "pass", words, off, "s", CLOCK_WARN_S)
    return _item("clock", "warn", f"{words}: more than {CLOCK_WARN_S:g} s (its clock is not set?)", off, "s",
                 CLOCK_WARN_S)


def _km(m: float) -> str:
    return f"{m / 1000:.1f} km" if m >= 1000 else f"{m:.0f} m"


def _chart(w: PartWater) -> PreflightItem:
    """The part against the chart: a fail where it crosses what the chart forbids, and where the
    depth is not known, said so (the operator sees what was checked and what could not be)."""
    if w.problems:
        return _item("chart", "fail", f"{len(w.problems)} problem(s) on the chart: " + "; ".join(w.problems[:3]))
    if not w.charted:
        return _item("chart", "not_reported", f"the mission has no chart (no keep-out areas, no depth): its "
                     f"{_km(w.path_m)} of paths are not checked against the sea")
    zones = f"clear of {w.zones} keep-out area(s)"
    if not w.knows_depth:
        return _item("chart", "not_reported", f"{zones}; the mission has no depth data: the water along its "
                     f"{_km(w.path_m)} of paths is not known and min_depth_m {w.min_depth_m:g} m is not checked")
    water = ("no depth known along its paths" if w.least_m is None else
             f"least water {w.least_m:.1f} m along its {_km(w.path_m)} of paths (needs {w.min_depth_m:g} m)")
    if w.unknown_m >= DEPTH_STEP_M:
        return _item("chart", "not_reported", f"{zones}; {water}; depth not known along {_km(w.unknown_m)} "
                     "(outside the soundings)", w.least_m, "m", w.min_depth_m)
    return _item("chart", "pass", f"{zones}; {water}", w.least_m, "m", w.min_depth_m)


def _unheard(vehicle: str, system: str, chart: PreflightItem) -> PreflightVehicle:
    items = [_item("heard", "fail", f"{system} is not heard")]
    items += [_item(k, "not_reported", f"{system} is not heard")
              for k in ("op_mode", "plan", "gps", "fuel", "entities", "position", "clock")]
    items.append(chart)
    return PreflightVehicle(vehicle=vehicle, system=system, imc_id=None, status="fail", items=items)


async def check(plan: PlanDocument, mission: Mission, options: FleetOptions, link: ImcLink, *,
                labels: dict[str, list[str]] | None = None, entity_wait_s: float = ENTITY_WAIT_S) -> PreflightReport:
    """The checklist of every plan vehicle with a part, against the system it is bound to.
    BindingError (422) for bindings that cannot be checked; nothing is sent but an EntityList QUERY
    to a system whose entities were not heard (waiting up to `entity_wait_s` for its answer).

    `labels` (vehicle -> the entity labels its part switches) when the caller has its maneuvers
    already; else they are built in a thread: building a survey's maneuvers takes ~0.2 s a vehicle
    here, seconds on a loaded machine, and the event loop must meanwhile fold in what the vehicles
    say (a check run after the loop was held reads every vehicle as not heard for that long: seen
    on three DUNE, "not heard for 10 s")."""
    bindings = dict(options.bindings)
    check_bindings(plan, mission, bindings)
    vehicles = busy_vehicles(plan)
    if labels is None:
        labels = await asyncio.to_thread(lambda: {
            vid: part_labels(plan, mission, vid, timed=options.timed, padding_s=options.padding_s)
            for vid in vehicles})
    # the chart's reading of each part: a triangulation of the soundings, so in a thread too
    charts = {vid: _chart(w) for vid, w in (await asyncio.to_thread(parts_water, mission, plan, vehicles)).items()}
    systems = {vid: link.system_named(bindings[vid]) for vid in vehicles}
    waiting = [s for vid, s in systems.items() if s is not None and labels[vid] and s.entities is None]
    for s in waiting:
        link.query_entities(s)
    end = time.monotonic() + entity_wait_s
    while waiting and any(s.entities is None for s in waiting) and time.monotonic() < end:
        await asyncio.sleep(0.1)
    now = time.monotonic()
    out: list[PreflightVehicle] = []
    for vid in vehicles:
        s = systems[vid]
        if s is None:
            out.append(_unheard(vid, bindings[vid], charts[vid]))
            continue
        need = sum(float(st.energy_wh) for st in plan.steps if st.vehicle == vid)
        items = [_heard(s, now), _op_mode(s), _plan(s), _gps(s, now),
                 _fuel(s, need, float(mission.vehicle(vid).battery_wh), now), _entities(s, labels[vid]),
                 _position(s, part_start(plan, mission, vid)), _clock(s), charts[vid]]
        worst = max(items, key=lambda i: _RANK[i.status]).status
        out.append(PreflightVehicle(vehicle=vid, system=bindings[vid], imc_id=s.imc_id,
                                    status="pass" if worst == "not_reported" else worst, items=items))
    failures = [f"{v.vehicle} ({v.system}) {i.item}: {i.message}" for v in out for i in v.items if i.status == "fail"]
    warnings = [f"{v.vehicle} ({v.system}) {i.item}: {i.message}" for v in out for i in v.items if i.status == "warn"]
    status = "fail" if failures else "warn" if warnings else "pass"
    return PreflightReport(plan_id=plan.id, checked_at=datetime.now(UTC).isoformat(timespec="milliseconds"),
                           status=status, vehicles=out, failures=failures, warnings=warnings)


def gate(report: PreflightReport, confirm_warnings: bool, confirmed_by: str | None) -> PreflightReport:
    """The report a dispatch goes on with; PreflightError when it may not (a fail, or warnings not
    confirmed by someone named)."""
    if report.failures:
        raise PreflightError(report)
    if report.warnings:
        if not (confirm_warnings and confirmed_by):
            raise PreflightError(report)
        return report.model_copy(update={"confirmed_by": confirmed_by,
                                         "confirmed_at": datetime.now(UTC).isoformat(timespec="milliseconds")})
    return report


def summary(report: PreflightReport) -> str:
    """The event's words: what passed, what was confirmed and by whom."""
    n = sum(len(v.items) for v in report.vehicles)
    unknown = [f"{v.vehicle} {i.item}" for v in report.vehicles for i in v.items if i.status == "not_reported"]
    head = f"pre-flight of {len(report.vehicles)} vehicle(s), {n} items: {report.status}"
    if unknown:
        head += f"; not reported: {', '.join(unknown)}"
    if report.warnings:
        head += f"; warnings confirmed by {report.confirmed_by}: " + "; ".join(report.warnings)
    return head
