"""A vehicle's part of a plan as one serialized IMC `PlanSpecification` (what DUNE loads).

The maneuvers come from `maneuvers.vehicle_maneuvers`; each becomes a `PlanManeuver` whose id
names the plan step (`007-s12-survey` = 7th maneuver, plan step 12) and whose `custom` field
carries `step=12;action=survey;task=area-1` for tracing. Maneuvers are chained in order by
`PlanTransition`s with the condition `ManeuverIsDone`. Positions are radians, z/z_units are DEPTH
for transit, communicate (0 = surface) and payloads without an altitude, ALTITUDE for surveys
and samples with a payload altitude; speeds are METERS_PS. A payload is switched on by a
`SetEntityParameters` (entity = the payload's DUNE label, `Active=true`) in the maneuver's
start_actions and off (`Active=false`) in its end_actions (a vehicle whose `entities` maps the
payload to null gets no switch).

Every maneuver that has a `timeout` gets one sized on the time the plan gives it: twice that plus
two minutes (`timeout_s`; NEPTUS sends 10,000 s for any maneuver, which on a 60-s loiter hides a
stuck vehicle for hours). DUNE fails the plan when a maneuver overruns it. A Goto's yaw is -1,
DUNE's "don't care" (0 would be "head north at the end"). A PopUp surfaces where the vehicle is
and keeps station there for its `duration` (`FLG_CURR_POS | FLG_WAIT_AT_SURFACE |
FLG_STATION_KEEP`): with `FLG_CURR_POS` alone DUNE ignores `duration` and waits for a fix.

Timed plans carry `ScheduledGoto`s whose `arrival_time` is absolute: the plan's time plus
`dispatch_at` (Unix seconds in the vehicle's clock; default: now, rounded to the second). A
simulated DUNE's clock runs at its time multiplier: give it `dispatch_at` from the timestamps of
its own messages, not the wall clock.

    python -m pierside.execution.imc_export PLAN.json MISSION.json VEHICLE -o out.imc [--timed --padding-s 60]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import imcpy

from ..core.geo import LocalFrame
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import maneuvers as mv

_Z = {"DEPTH": imcpy.ZUnits.DEPTH, "ALTITUDE": imcpy.ZUnits.ALTITUDE}
_DELAYED = {
    "RESUME": imcpy.ScheduledGoto.DelayedBehaviorEnum.RESUME,
    "SKIP": imcpy.ScheduledGoto.DelayedBehaviorEnum.SKIP,
    "FAIL": imcpy.ScheduledGoto.DelayedBehaviorEnum.FAIL,
}


def parse_instant(text: str) -> float:
    """A dispatch instant from the command line: Unix seconds ("1781600000.5") or ISO 8601
    ("2026-12-16T05:00:00Z"; without a zone: UTC). ValueError names what was wrong."""
    try:
        value = float(text)
    except ValueError:
        try:
            when = datetime.fromisoformat(text.strip().replace("Z", "+00:00").replace("z", "+00:00"))
        except ValueError:
            raise ValueError(f"--dispatch-at {text!r} is neither Unix seconds nor an ISO 8601 time") from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=UTC)
        value = when.timestamp()
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"--dispatch-at {text!r} is not a time after 1970")
    return value


def plan_id_for(plan: PlanDocument, vehicle: str) -> str:
    return f"{plan.id}-{vehicle}"[:64]


TIMEOUT_FACTOR = 2.0
TIMEOUT_MARGIN_S = 120.0
IMC_MAX_TIMEOUT_S = 65535  # uint16 seconds
YAW_DONT_CARE = -1.0


def timeout_s(expected_s: float) -> int:
    """A maneuver's timeout: twice the time the plan gives it plus two minutes, in uint16 s."""
    return min(IMC_MAX_TIMEOUT_S, math.ceil(TIMEOUT_FACTOR * max(0.0, expected_s) + TIMEOUT_MARGIN_S))


def _settings_msgs(settings: list[mv.PayloadSetting]) -> list[Any]:
    out = []
    for st in settings:
        msg = imcpy.SetEntityParameters()
        msg.name = st.entity
        for k, v in st.params.items():
            p = imcpy.EntityParameter()
            p.name = k
            p.value = v
            msg.params.append(p)
        out.append(msg)
    return out


def _maneuver_msg(m: mv.Maneuver, dispatch_at: float) -> Any:
    lat, lon = math.radians(m.lat), math.radians(m.lon)
    if isinstance(m, mv.ScheduledGoto):
        msg = imcpy.ScheduledGoto()
        msg.arrival_time = float(dispatch_at + m.arrival_s)
        msg.travel_z = float(m.travel_z)
        msg.travel_z_units = _Z[m.travel_z_units]
        msg.delayed = _DELAYED[m.delayed]
    elif isinstance(m, mv.Goto):
        msg = imcpy.Goto()
        msg.yaw = YAW_DONT_CARE
    elif isinstance(m, mv.FollowPath):
        msg = imcpy.FollowPath()
        frame = LocalFrame(m.lon, m.lat)
        for p in m.points:
            x_east, y_north = frame.to_xy(p)
            pp = imcpy.PathPoint()
            pp.x, pp.y, pp.z = float(y_north), float(x_east), 0.0  # IMC: x north, y east, z down (offsets)
            msg.points.append(pp)
    elif isinstance(m, mv.Loiter):
        msg = imcpy.Loiter()
        msg.type = imcpy.Loiter.LoiterTypeEnum.CIRCULAR
        msg.radius = float(m.radius_m)
        msg.direction = imcpy.Loiter.DirectionEnum.CLOCKW
        msg.duration = int(round(m.duration_s))
    elif isinstance(m, mv.StationKeeping):
        msg = imcpy.StationKeeping()
        msg.radius = float(m.radius_m)
        msg.duration = int(round(m.duration_s))
    elif isinstance(m, mv.PopUp):
        msg = imcpy.PopUp()
        msg.duration = int(round(m.duration_s))
        msg.radius = float(m.radius_m)
        flags = 0
        if m.current_position:
            flags |= int(imcpy.PopUp.FlagsBits.CURR_POS)
        if m.wait_at_surface:
            flags |= int(imcpy.PopUp.FlagsBits.WAIT_AT_SURFACE) | int(imcpy.PopUp.FlagsBits.STATION_KEEP)
        msg.flags = flags
    else:  # pragma: no cover - every Maneuver subclass is handled above
        raise TypeError(f"no IMC message for {type(m).__name__}")
    msg.lat, msg.lon = lat, lon
    msg.z = float(m.z)
    msg.z_units = _Z[m.z_units]
    if hasattr(msg, "speed") and not isinstance(m, mv.ScheduledGoto):
        msg.speed = float(m.speed_mps)
        msg.speed_units = imcpy.SpeedUnits.METERS_PS
    if hasattr(msg, "timeout"):
        msg.timeout = timeout_s(m.expected_s)
    if hasattr(msg, "custom"):
        msg.custom = f"step={m.step};action={m.action};task={m.task or ''};role={m.role}"
    return msg


def plan_specification(plan: PlanDocument, mission: Mission, vehicle: str, *, timed: bool = False,
                       padding_s: float = 0.0, dispatch_at: float | None = None) -> Any:
    """The imcpy `PlanSpecification` object for one vehicle (KeyError for an unknown vehicle)."""
    mission.vehicle(vehicle)
    at = float(round(time.time())) if dispatch_at is None else float(dispatch_at)
    mans = mv.vehicle_maneuvers(plan, mission, vehicle, timed=timed, padding_s=padding_s)
    spec = imcpy.PlanSpecification()
    spec.plan_id = plan_id_for(plan, vehicle)
    spec.description = (f"Pierside plan {plan.id} (mission {plan.mission_id}) for {vehicle}: "
                        f"{len(mans)} maneuvers" + (f", timed, padding {padding_s:g} s, dispatch {at:.0f}"
                                                    if timed else ""))
    spec.vnamespace = "pierside"
    for m in mans:
        pm = imcpy.PlanManeuver()  # fill completely before appending: the list stores a copy
        pm.maneuver_id = m.man_id
        pm.data = _maneuver_msg(m, at)
        for a in _settings_msgs(m.start_settings):
            pm.start_actions.append(a)
        for a in _settings_msgs(m.end_settings):
            pm.end_actions.append(a)
        spec.maneuvers.append(pm)
    for a, b in zip(mans, mans[1:], strict=False):
        tr = imcpy.PlanTransition()
        tr.source_man = a.man_id
        tr.dest_man = b.man_id
        tr.conditions = "ManeuverIsDone"
        spec.transitions.append(tr)
    spec.start_man_id = mans[0].man_id if mans else ""
    return spec


def export_vehicle_plan(plan: PlanDocument, mission: Mission, vehicle: str, *, timed: bool = False,
                        padding_s: float = 0.0, dispatch_at: float | None = None) -> bytes:
    """One serialized IMC PlanSpecification (header, payload, CRC: what DUNE's PlanDB reads)."""
    if plan.status != "solved":
        raise ValueError(f"plan {plan.id} is {plan.status}, not solved: nothing to export")
    spec = plan_specification(plan, mission, vehicle, timed=timed, padding_s=padding_s, dispatch_at=dispatch_at)
    return bytes(imcpy.Packet.serialize(spec))


# -- decoding (tests, tools) -------------------------------------------------------------------
def _actions(lst: Any) -> list[dict[str, Any]]:
    out = []
    for a in lst:
        item: dict[str, Any] = {"type": a.msg_name}
        if a.msg_name == "SetEntityParameters":
            item["entity"] = a.name
            item["params"] = {p.name: p.value for p in a.params}
        out.append(item)
    return out


_MAN_ID = re.compile(r"^\d+-s(\d+)-([a-z]+)$")


def _maneuver_dict(pm: Any) -> dict[str, Any]:
    d = pm.data
    out: dict[str, Any] = {"id": pm.maneuver_id, "type": d.msg_name}
    for f in ("lat", "lon", "z", "speed", "duration", "radius", "arrival_time", "travel_z", "flags", "timeout",
              "yaw"):
        if hasattr(d, f):
            out[f] = getattr(d, f)
    for f in ("z_units", "speed_units", "travel_z_units", "delayed", "type"):
        if hasattr(d, f) and f != "type":
            out[f] = getattr(d, f).name
    if d.msg_name == "Loiter":
        out["loiter_type"] = d.type.name
    if hasattr(d, "points"):
        out["points"] = [{"x": p.x, "y": p.y, "z": p.z} for p in d.points]
    # the maneuver id names the plan step: "<n>-s<step>-<move|popup|wait|survey|sample|communicate>"
    m = _MAN_ID.match(pm.maneuver_id)
    if m:
        what = m.group(2)
        out["step"] = int(m.group(1))
        out["role"] = what if what in ("popup", "wait") else "step"
        out["action"] = "move" if what == "popup" else (None if what == "wait" else what)
    if hasattr(d, "custom"):
        out["custom"] = d.custom
        kv = dict(x.split("=", 1) for x in d.custom.split(";") if "=" in x)
        if "step" in kv:
            out["step"] = int(kv["step"])
            out["action"] = kv.get("action")
            out["task"] = kv.get("task") or None
            out["role"] = kv.get("role")
    out["start_actions"] = _actions(pm.start_actions)
    out["end_actions"] = _actions(pm.end_actions)
    return out


def decode_plan(data: bytes) -> dict[str, Any]:
    """A serialized PlanSpecification -> {plan_id, description, start_man_id, maneuvers (in the
    order the transitions chain them), transitions}. Raises ValueError for anything else."""
    try:
        msg = imcpy.Packet.deserialize(bytes(data))
    except Exception as e:
        raise ValueError(f"not an IMC message: {e}") from e
    if msg is None or msg.msg_name != "PlanSpecification":
        raise ValueError(f"not a PlanSpecification: {getattr(msg, 'msg_name', None)}")
    mans = {pm.maneuver_id: _maneuver_dict(pm) for pm in msg.maneuvers}
    nxt = {t.source_man: t.dest_man for t in msg.transitions}
    order, cur, seen = [], msg.start_man_id, set()
    while cur and cur in mans and cur not in seen:
        order.append(mans[cur])
        seen.add(cur)
        cur = nxt.get(cur)
    order += [m for k, m in mans.items() if k not in seen]
    return {
        "plan_id": msg.plan_id,
        "description": msg.description,
        "start_man_id": msg.start_man_id,
        "maneuvers": order,
        "transitions": [{"source": t.source_man, "dest": t.dest_man, "conditions": t.conditions}
                        for t in msg.transitions],
    }


def decode_plan_specification(data: bytes) -> list[dict[str, Any]]:
    """The maneuvers of a serialized PlanSpecification, in execution order, as dicts
    (lat/lon in radians as stored; z, z_units, speed, speed_units, duration, points,
    start_actions/end_actions, and the plan step each came from)."""
    return decode_plan(data)["maneuvers"]


# -- CLI ------------------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pierside imc",
                                 description="Write one vehicle's part of a plan as an IMC PlanSpecification.")
    ap.add_argument("plan", type=Path, help="plan document (JSON)")
    ap.add_argument("mission", type=Path, help="mission document (JSON)")
    ap.add_argument("vehicle", help="vehicle id")
    ap.add_argument("-o", "--output", type=Path, help="output file (default: <plan id>-<vehicle>.imc)")
    ap.add_argument("--timed", action="store_true", help="ScheduledGoto arrivals on the padded schedule")
    ap.add_argument("--padding-s", type=float, default=0.0, help="slack per action for --timed, seconds")
    ap.add_argument("--dispatch-at", default=None,
                    help="dispatch instant for --timed, Unix seconds or ISO 8601, in the vehicle's clock (default: now)")
    args = ap.parse_args(list(argv) if argv is not None else None)
    try:
        plan = PlanDocument.model_validate(json.loads(args.plan.read_text()))
        mission = Mission.model_validate(json.loads(args.mission.read_text()))
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.padding_s < 0:
        print("error: --padding-s must be >= 0", file=sys.stderr)
        return 2
    try:
        dispatch_at = parse_instant(args.dispatch_at) if args.dispatch_at is not None else None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        data = export_vehicle_plan(plan, mission, args.vehicle, timed=args.timed, padding_s=args.padding_s,
                                   dispatch_at=dispatch_at)
    except KeyError:
        print(f"error: no vehicle {args.vehicle!r} in the mission", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = args.output or Path(f"{plan_id_for(plan, args.vehicle)}.imc")
    out.write_bytes(data)
    n = len(decode_plan_specification(data))
    print(f"{out}: PlanSpecification {plan_id_for(plan, args.vehicle)!r}, {n} maneuvers, {len(data)} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
