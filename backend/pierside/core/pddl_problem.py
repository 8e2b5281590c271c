"""Instance -> unified-planning problem on the domain read from `domains/auv.pddl`.

The domain is parsed, never restated here: this module only adds objects, the initial state and
the goals. PDDL names are sanitised, lower-case and unique (planners fold case); `names` maps
them back to the mission's ids for decoding.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

from unified_planning.io import PDDLReader, PDDLWriter
from unified_planning.model import Object, Problem
from unified_planning.model.metrics import MinimizeMakespan

from .instance import Instance

DOMAIN_FILE = "auv.pddl"


def domains_dir() -> Path:
    env = os.environ.get("PIERSIDE_DOMAINS_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "domains"


def domain_path() -> Path:
    return domains_dir() / DOMAIN_FILE


@lru_cache(maxsize=4)
def _domain_text(path: str, mtime: float) -> str:
    return Path(path).read_text()


def read_domain() -> Problem:
    """A fresh unified-planning problem holding only the domain (types, fluents, actions)."""
    path = domain_path()
    text = _domain_text(str(path), path.stat().st_mtime)
    return PDDLReader().parse_problem_string(text)


@dataclass
class Encoding:
    problem: Problem
    # PDDL object name -> ("vehicle" | "task" | "location" | "payload" | "phenomenon", id)
    names: dict[str, tuple[str, str]]

    @property
    def object_count(self) -> int:
        return len(self.names)

    def texts(self) -> tuple[str, str]:
        w = PDDLWriter(self.problem)
        return w.get_domain(), w.get_problem()


PDDL_MAX = 1e12  # what stands for a number too large to write (a rate of a near-zero speed: inf)


def _num(x: float) -> Fraction:
    # planners read decimals, and UP's writer prints 10 significant digits: round to what it can
    # write exactly (a rate like 1/360 has no finite decimal at all); a valid mission can still
    # make a rate overflow (speed_mps 1e-310 gives move-wh-per-m = inf): clamped, never a 500
    v = float(x)
    if not math.isfinite(v):
        v = PDDL_MAX if v > 0 or math.isnan(v) else -PDDL_MAX
    return Fraction(f"{max(-PDDL_MAX, min(PDDL_MAX, v)):.10g}")


class _Namer:
    def __init__(self) -> None:
        self.used: set[str] = set()
        self.names: dict[str, tuple[str, str]] = {}

    def __call__(self, kind: str, ident: str, prefix: str) -> str:
        base = prefix + re.sub(r"[^a-z0-9-]+", "-", ident.lower()).strip("-")
        name, k = base, 1
        while name in self.used:
            k += 1
            name = f"{base}-{k}"
        self.used.add(name)
        self.names[name] = (kind, ident)
        return name


def encode(inst: Instance, *, tasks: list[str] | None = None, metric: bool = True) -> Encoding:
    """Build the problem for the given tasks (default all) and the available vehicles."""
    p = read_domain()
    p.name = re.sub(r"[^a-z0-9-]+", "-", inst.mission.name.lower()).strip("-") or "mission"
    T = {t.name: t for t in p.user_types}
    F = {f.name: f for f in p.fluents}
    namer = _Namer()
    task_ids = list(inst.tasks) if tasks is None else tasks
    vehicle_ids = inst.active_vehicles

    loc_obj: dict[str, Object] = {}
    for name in inst.locations:
        loc_obj[name] = Object(namer("location", name, "l-"), T["location"])
    veh_obj = {v: Object(namer("vehicle", v, "v-"), T["vehicle"]) for v in vehicle_ids}
    used_payloads = sorted({inst.tasks[t].payload for t in task_ids})
    pay_obj = {pl: Object(namer("payload", pl, "p-"), T["payload"]) for pl in used_payloads}
    task_obj = {t: Object(namer("task", t, "t-"), T["task"]) for t in task_ids}
    phen_obj = {t: Object(namer("phenomenon", t, "x-"), T["phenomenon"]) for t in task_ids}
    for group in (loc_obj, veh_obj, pay_obj, task_obj, phen_obj):
        p.add_objects(group.values())

    init = p.set_initial_value
    occupied = {inst.vehicles[v].start for v in inst.vehicles}  # parked vehicles block places too
    for name, obj in loc_obj.items():
        if name not in occupied:
            init(F["free"](obj), True)
    for v, vo in veh_obj.items():
        info = inst.vehicles[v]
        init(F["at"](vo, loc_obj[info.start]), True)
        init(F["base"](vo, loc_obj[info.depot]), True)
        init(F["speed"](vo), _num(info.speed))
        init(F["battery-level"](vo), _num(info.battery_wh))
        init(F["move-wh-per-m"](vo), _num(info.move_wh_per_m))
        for pl in info.payloads & set(pay_obj):
            init(F["has"](vo, pay_obj[pl]), True)
    for pl, po in pay_obj.items():
        power = next(inst.tasks[t].power_w for t in task_ids if inst.tasks[t].payload == pl)
        init(F["payload-wh-per-s"](po), _num(power / 3600.0))
    for t in task_ids:
        info, to, xo = inst.tasks[t], task_obj[t], phen_obj[t]
        init(F["task-desc"](to, xo, pay_obj[info.payload]), True)
        for loc in info.locs:
            init(F["at-phen"](xo, loc_obj[loc]), True)
        if info.is_survey:
            init(F["survey-task"](to), True)
            init(F["area-free"](xo), True)
            init(F["survey-length"](to), _num(info.length_m))
        else:
            init(F["sample-task"](to), True)
            init(F["sample-duration"](to), _num(info.sample_s))
        p.add_goal(F["data"](to))
    init(F["communicate-duration"](), _num(inst.communicate_s))
    # every pair: LPG reads an undefined distance as 0, an instant free move
    names = list(loc_obj)
    dist = F["dist"]
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = _num(inst.dist(a, b))
            init(dist(loc_obj[a], loc_obj[b]), d)
            init(dist(loc_obj[b], loc_obj[a]), d)
    if metric:
        p.add_quality_metric(MinimizeMakespan())
    return Encoding(problem=p, names=namer.names)
