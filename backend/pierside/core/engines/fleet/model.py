"""A compact numeric model of a mission for the fleet engine.

Everything the search needs, as arrays indexed by small integers:

- vehicles `v`: speed (m/s), battery (Wh), propulsion energy per metre (Wh/m), start and depot
  location, payload set;
- locations `l`: symmetric distance matrices in metres, `dist` never more and `dist_high` never
  less than the geodesic distance (the same geodesics off the UP problem; from a compiled
  instance, planar distances in its local frame with a margin: see `_distances`);
- tasks `t`: survey or sample, payload, payload power, survey path length or sample duration,
  and its one (sample) or two (survey: entry, exit) locations;
- nodes `n = 2*t + o`: a task flown in orientation `o`. A survey's node 0 enters at its entry
  and leaves at its exit, node 1 the other way round; a sample's two nodes are the same point
  (so every task has exactly two nodes and the search can flip orientations blindly).

Because a vehicle's speed is constant, both its travel time and its propulsion energy are its
travel distance times a constant, so routes are scored in metres and converted per vehicle:
`time = cost / speed + sum(task_s + communicate_s)`, `energy = cost * wh_per_m + sum(task_wh)`.

What DUNE does beyond distance / speed (`core/dune_timing.py`, added by the decoder to every
engine's plan) is in the model too, so a plan the engines call feasible stays so once decoded:

- a sample's loiter run-out and join, (radius + 2 m) / speed, is part of its `task_s` (and its
  payload energy, `task_wh`), held samples excepted (the data is on board: no loiter);
- a move out of a sample's loiter goes back to the point first (`dune_timing.loiter_exit_s`): an
  allowance on the arcs out of such a place, charged at its speed class's slowest speed;
- a move longer than `popup_after_m` that leads to a task ends with a PopUp, and the task then
  starts where the PopUp left the vehicle (`popup_s` = `dune_timing.POPUP_STEP_S`, at the
  vehicle's propulsion power). A vehicle's `cost_of(v)` is `dist_high` plus that allowance in
  metres on such arcs, `popup_s` times its speed class's speed: vehicles are grouped into at most
  `MAX_SPEED_CLASSES` classes of speed (fewer when the matrices would not fit `CLASS_ENTRIES`), each
  charged at its fastest member's speed, so the charge is exact for a vehicle alone in its class or
  with others of its speed, and a little more than the PopUp for a slower one in a shared class
  (never less: plans keep their batteries). The move home ends with the communicates, so arcs into
  a depot carry none. `dist` stays the plain metres, never too long (the lower bound reads it).

`from_instance` reads a compiled `Instance`; `from_up_problem` rebuilds the same model from the
unified-planning problem `pierside.core.pddl_problem.encode` produces (its initial state), so the
engine can also run behind unified-planning's `OneshotPlanner`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import dune_timing
from ...instance import HELD_PAYLOAD_PREFIX

if TYPE_CHECKING:  # pragma: no cover
    from ...instance import Instance

ENERGY_TOL_WH = 1e-6  # keep this much in hand: the checker fails a battery below -1e-6 Wh
POPUP_MARGIN_M = 1.0
# one cost matrix per speed class: a PopUp charged at another vehicle's speed is 49 s for it only
# when the speeds agree (a 1.0 m/s LAUV charged at 1.6 m/s pays 78 s a PopUp); the classes' matrices
# (numpy and nested lists, ~40 bytes an entry) are kept within CLASS_ENTRIES entries in all
MAX_SPEED_CLASSES = 4
CLASS_ENTRIES = 6_000_000


@dataclass
class FleetModel:
    vehicle_ids: list[str]
    speed: np.ndarray  # (V,) m/s
    battery_wh: np.ndarray  # (V,)
    wh_per_m: np.ndarray  # (V,) propulsion energy per metre
    start: np.ndarray  # (V,) location index
    depot: np.ndarray  # (V,) location index
    payloads: list[frozenset[str]]
    loc_names: list[str]
    dist: np.ndarray  # (L, L) metres, symmetric, zero diagonal: never more than the geodesic distance
    task_ids: list[str]
    is_survey: np.ndarray  # (T,) bool
    task_payload: list[str]
    power_w: np.ndarray  # (T,) payload power
    length_m: np.ndarray  # (T,) survey path length (0 for samples)
    sample_s: np.ndarray  # (T,) sample duration (0 for surveys)
    task_locs: list[tuple[int, ...]]  # sample: (point,); survey: (entry, exit)
    comm_s: float
    blocked: frozenset[int] = frozenset()  # locations a parked (unavailable) vehicle occupies
    join_m: np.ndarray | None = None  # (T,) a sample's loiter run-out in metres (None: none)
    popup_s: float = 0.0  # a PopUp's seconds after a long move into a task
    popup_after_m: float = math.inf  # moves longer than this into a task end with a PopUp
    dist_high: np.ndarray | None = None  # (L, L) never less than the geodesic distance (None: dist)
    # the chart: one `dist_high` per depth class of vehicles (None: one class, `dist_high`), and
    # each vehicle's class; `dist` is then the shortest of the classes and `dist_high` the longest
    class_dist_high: list[np.ndarray] | None = None
    depth_class: np.ndarray | None = None  # (V,)
    # derived in __post_init__
    capable: np.ndarray = field(init=False, repr=False)  # (V, T) bool
    task_s: np.ndarray = field(init=False, repr=False)  # (V, T) seconds doing the task
    task_wh: np.ndarray = field(init=False, repr=False)  # (V, T) energy doing the task
    node_in: np.ndarray = field(init=False, repr=False)  # (2T,) location entered
    node_out: np.ndarray = field(init=False, repr=False)  # (2T,) location left
    popup: np.ndarray = field(init=False, repr=False)  # (L, L) bool: a move a -> b ends with a PopUp
    speed_class: np.ndarray = field(init=False, repr=False)  # (V,) the vehicle's class of speed
    class_speed: np.ndarray = field(init=False, repr=False)  # (C,) the speed a class's PopUps are charged at
    costs: list[np.ndarray] = field(init=False, repr=False)  # per class: (L, L) metres charged a move
    cost_class: np.ndarray = field(init=False, repr=False)  # (V,) index into costs
    popups: list[np.ndarray] = field(init=False, repr=False)  # per depth class: `popup`
    exits: np.ndarray = field(init=False, repr=False)  # (L, L) bool: a move a -> b leaves a loiter
    exit_m: np.ndarray = field(init=False, repr=False)  # (V,) the allowance on such a move, metres
    _nested: list[list[list[float]] | None] = field(init=False, repr=False)  # costs as nested lists

    def __post_init__(self) -> None:
        V, T = len(self.vehicle_ids), len(self.task_ids)
        self.speed = np.asarray(self.speed, dtype=float).reshape(V)
        self.battery_wh = np.asarray(self.battery_wh, dtype=float).reshape(V)
        self.wh_per_m = np.asarray(self.wh_per_m, dtype=float).reshape(V)
        self.start = np.asarray(self.start, dtype=np.int64).reshape(V)
        self.depot = np.asarray(self.depot, dtype=np.int64).reshape(V)
        self.is_survey = np.asarray(self.is_survey, dtype=bool).reshape(T)
        self.power_w = np.asarray(self.power_w, dtype=float).reshape(T)
        self.length_m = np.asarray(self.length_m, dtype=float).reshape(T)
        self.sample_s = np.asarray(self.sample_s, dtype=float).reshape(T)
        L = len(self.loc_names)
        self.dist = np.asarray(self.dist, dtype=float).reshape(L, L)
        self.dist_high = self.dist if self.dist_high is None else np.asarray(self.dist_high, dtype=float).reshape(L, L)
        self.capable = np.array(
            [[self.task_payload[t] in self.payloads[v] for t in range(T)] for v in range(V)], dtype=bool
        ).reshape(V, T)
        self.join_m = np.zeros(T) if self.join_m is None else np.asarray(self.join_m, dtype=float).reshape(T)
        sv = self.speed[:, None]
        surv = self.is_survey[None, :]
        dur_survey = self.length_m[None, :] / sv
        dur_sample = self.sample_s[None, :] + self.join_m[None, :] / np.where(sv > 0, sv, np.inf)
        self.task_s = np.where(surv, dur_survey, dur_sample)
        # a task reached by a PopUp starts with the way back from where it left the vehicle: its time
        # is on the PopUp's arc (`popup_s`, at propulsion power), the payload's power over it here,
        # charged to every task (never optimistic: a few hundredths of a Wh)
        after_wh = self.power_w[None, :] * dune_timing.AFTER_POPUP_S / 3600.0
        wh_survey = (self.wh_per_m[:, None] * self.length_m[None, :] + self.power_w[None, :] * dur_survey / 3600.0
                     + after_wh)
        wh_sample = self.power_w[None, :] * dur_sample / 3600.0 + after_wh
        self.task_wh = np.where(surv, wh_survey, wh_sample)
        node_in = np.empty(2 * T, dtype=np.int64)
        node_out = np.empty(2 * T, dtype=np.int64)
        for t, locs in enumerate(self.task_locs):
            a, b = locs[0], locs[-1]
            node_in[2 * t], node_out[2 * t] = a, b
            node_in[2 * t + 1], node_out[2 * t + 1] = b, a
        self.node_in, self.node_out = node_in, node_out
        # a PopUp on every long move into a place a task is at; a depot no task is at is only
        # ever reached by the move home (POPUP_MARGIN_M: the decoder measures the same geodesic
        # in its own way, so a move within a metre of the threshold counts as long)
        task_places = np.zeros(L, dtype=bool)
        for locs in self.task_locs:
            task_places[list(locs)] = True
        into = task_places | ~np.isin(np.arange(L), self.depot)
        if self.class_dist_high is None:
            highs = [self.dist_high]
            self.depth_class = np.zeros(V, dtype=np.int64)
        else:
            highs = [np.asarray(h, dtype=float).reshape(L, L) for h in self.class_dist_high]
            self.depth_class = np.asarray(self.depth_class, dtype=np.int64).reshape(V)
        self.class_dist_high = highs
        self.popups = []
        for h in highs:
            pop = (h > self.popup_after_m - POPUP_MARGIN_M) & into[None, :]
            np.fill_diagonal(pop, False)
            self.popups.append(pop)
        self.popup = self.popups[0]
        # a move out of a place where a sample loiters goes back to its point first
        # (dune_timing.loiter_exit_s): an allowance on every arc out of such a place
        loiters = np.zeros(L, dtype=bool)
        for t, locs in enumerate(self.task_locs):
            if not self.is_survey[t] and self.join_m[t] > 0:
                loiters[locs[0]] = True
        self.exits = loiters[:, None] & ~np.eye(L, dtype=bool)
        n_depth = len(highs)
        n_classes = max(1, min(MAX_SPEED_CLASSES, CLASS_ENTRIES // max(1, L * L * n_depth)))
        self.speed_class, self.class_speed = speed_classes(self.speed, n_classes)
        # the exit is LOITER_EXIT_M / speed - ARRIVAL_S: charged at the class's slowest speed, so
        # never less than a member's (exact for a vehicle alone in its class or with its speed)
        slowest = np.array([self.speed[self.speed_class == c].min() if np.any(self.speed_class == c) else s
                            for c, s in enumerate(self.class_speed)], dtype=float)
        exit_m = np.maximum(0.0, dune_timing.LOITER_EXIT_M - dune_timing.ARRIVAL_S * slowest)
        self.exit_m = exit_m[self.speed_class]  # (V,) metres charged on an arc out of a loiter
        # a vehicle's cost matrix: its class of speed (PopUps) and of depth (the ways it may take)
        pairs = sorted({(int(a), int(b)) for a, b in zip(self.speed_class, self.depth_class, strict=True)})
        which = {p: i for i, p in enumerate(pairs)}
        self.cost_class = np.array([which[(int(a), int(b))] for a, b in zip(self.speed_class, self.depth_class,
                                                                             strict=True)], dtype=np.int64)
        self.costs = [highs[d] + self.popups[d] * (self.popup_s * float(self.class_speed[c]))
                      + self.exits * float(exit_m[c]) for c, d in pairs]
        self._nested = [None] * len(self.costs)

    # -- what a move costs ----------------------------------------------------------------------
    def cost_of(self, v: int) -> np.ndarray:
        """(L, L) metres charged vehicle v for a move, its PopUps included (asymmetric)."""
        return self.costs[int(self.cost_class[v])]

    def high_of(self, v: int) -> np.ndarray:
        """(L, L) metres of vehicle v's ways (never less than what it flies), PopUps aside."""
        return self.class_dist_high[int(self.depth_class[v])]  # type: ignore[index]

    def exit_s(self, v: int) -> float:
        """Seconds vehicle v is charged for leaving a loiter (the way back to its point)."""
        return float(self.exit_m[v]) / float(self.speed[v])

    def popup_of(self, v: int) -> np.ndarray:
        return self.popups[int(self.depth_class[v])]

    def D_of(self, v: int) -> list[list[float]]:
        """`cost_of(v)` as nested lists (fast scalar reads), made when first asked for: a class
        whose vehicles have no route to polish never needs them (~32 bytes an entry)."""
        c = int(self.cost_class[v])
        nested = self._nested[c]
        if nested is None:  # two threads may both build it: the same lists, one kept
            nested = self._nested[c] = self.costs[c].tolist()
        return nested

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_vehicles(self) -> int:
        return len(self.vehicle_ids)

    @property
    def n_tasks(self) -> int:
        return len(self.task_ids)

    # -- single routes -------------------------------------------------------------------------
    def route_dist(self, v: int, nodes: list[int]) -> float:
        """Metres travelled (moves only) by vehicle v flying `nodes` from its start to its depot."""
        if not nodes:
            return 0.0
        D, nin, nout = self.D_of(v), self.node_in, self.node_out
        d = D[int(self.start[v])][int(nin[nodes[0]])]
        for a, b in zip(nodes, nodes[1:], strict=False):
            d += D[int(nout[a])][int(nin[b])]
        return d + D[int(nout[nodes[-1]])][int(self.depot[v])]

    def service_s(self, v: int, nodes: list[int]) -> float:
        return float(sum(self.task_s[v, n >> 1] for n in nodes)) + self.comm_s * len(nodes)

    def service_wh(self, v: int, nodes: list[int]) -> float:
        return float(sum(self.task_wh[v, n >> 1] for n in nodes))

    def route_time(self, v: int, nodes: list[int]) -> float:
        if not nodes:
            return 0.0
        return self.route_dist(v, nodes) / float(self.speed[v]) + self.service_s(v, nodes)

    def route_energy(self, v: int, nodes: list[int]) -> float:
        if not nodes:
            return 0.0
        return self.route_dist(v, nodes) * float(self.wh_per_m[v]) + self.service_wh(v, nodes)

    def makespan(self, routes: list[list[int]]) -> float:
        return max((self.route_time(v, r) for v, r in enumerate(routes)), default=0.0)

    def feasible(self, routes: list[list[int]]) -> list[str]:
        """Problems with a full solution (each task once, capable vehicles, batteries)."""
        errs: list[str] = []
        seen: dict[int, int] = {}
        for v, r in enumerate(routes):
            for n in r:
                t = n >> 1
                if t in seen:
                    errs.append(f"task {self.task_ids[t]} twice")
                seen[t] = v
                if not self.capable[v, t]:
                    errs.append(f"task {self.task_ids[t]} on incapable {self.vehicle_ids[v]}")
            e = self.route_energy(v, r)
            if e > self.battery_wh[v] - ENERGY_TOL_WH:
                errs.append(f"{self.vehicle_ids[v]} needs {e:.3f} Wh of {self.battery_wh[v]:.3f}")
        for t in range(self.n_tasks):
            if t not in seen:
                errs.append(f"task {self.task_ids[t]} not done")
        return errs

    # -- single tasks --------------------------------------------------------------------------
    def round_trips(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, T) arrays of round-trip seconds and Wh (inf where the vehicle is not capable)."""
        # plain distances, no PopUps: what no route can undercut (the bound and the diagnosis
        # read these; a route through other tasks may dodge a PopUp the direct move would have)
        d0 = self.dist[self.start[:, None], self.node_in[None, :]] + self.dist[
            self.node_out[None, :], self.depot[:, None]
        ]  # (V, 2T)
        d = np.minimum(d0[:, 0::2], d0[:, 1::2])
        secs = d / self.speed[:, None] + self.task_s + self.comm_s
        wh = d * self.wh_per_m[:, None] + self.task_wh
        secs = np.where(self.capable, secs, np.inf)
        wh = np.where(self.capable, wh, np.inf)
        return secs, wh

    def usable(self) -> np.ndarray:
        """(V, T) bool: capable, and the round trip alone fits the battery, and not blocked."""
        _, wh = self.round_trips()
        ok = self.capable & (wh <= self.battery_wh[:, None] - ENERGY_TOL_WH)
        if self.blocked:
            for t, locs in enumerate(self.task_locs):
                if any(loc in self.blocked for loc in locs):
                    ok[:, t] = False
        return ok

    def allowed(self) -> np.ndarray:
        """`usable`, but a task at another vehicle's start or depot is left to that vehicle.

        The vehicle that starts or ends there occupies that place before it leaves and after it
        is back for good; another vehicle could only go there in between (and never if the owner
        has nothing to do), so the owner does it when it can.
        """
        ok = self.usable()
        home: dict[int, set[int]] = {}
        for v in range(self.n_vehicles):
            home.setdefault(int(self.start[v]), set()).add(v)
            home.setdefault(int(self.depot[v]), set()).add(v)
        for t, locs in enumerate(self.task_locs):
            owners = set().union(*(home.get(loc, set()) for loc in locs))
            if len(owners) == 1:
                w = owners.pop()
                if ok[w, t]:
                    ok[:, t] = False
                    ok[w, t] = True
        return ok

    def diagnose(self) -> list[tuple[str, str]]:
        """(task id, why) for every task no single vehicle can do at all."""
        out: list[tuple[str, str]] = []
        _, wh = self.round_trips()
        for t, tid in enumerate(self.task_ids):
            caps = np.flatnonzero(self.capable[:, t])
            if self.blocked and any(loc in self.blocked for loc in self.task_locs[t]):
                out.append((tid, f"task {tid}: its location is occupied by a parked (unavailable) vehicle"))
            elif caps.size == 0:
                out.append(
                    (tid, f"task {tid}: no available vehicle carries payload {self.task_payload[t]!r}")
                )
            else:
                v = int(caps[np.argmin(wh[caps, t] - self.battery_wh[caps])])
                if wh[v, t] > self.battery_wh[v] - ENERGY_TOL_WH:
                    out.append(
                        (
                            tid,
                            f"task {tid}: no capable vehicle has the energy (needs {wh[v, t]:.1f} Wh on "
                            f"{self.vehicle_ids[v]}, which has {self.battery_wh[v]:.1f} Wh)",
                        )
                    )
        return out

    # -- comparison (tests) --------------------------------------------------------------------
    def differences(self, other: FleetModel, rtol: float = 1e-6, atol: float = 1e-6) -> list[str]:
        """What differs between two models (ids, capability, numbers beyond the tolerance)."""
        diffs: list[str] = []
        for name in ("vehicle_ids", "task_ids", "loc_names", "task_payload", "task_locs"):
            if getattr(self, name) != getattr(other, name):
                diffs.append(f"{name}: {getattr(self, name)} != {getattr(other, name)}")
        if diffs:
            return diffs
        for name in (
            "speed", "battery_wh", "wh_per_m", "start", "depot", "dist", "dist_high", "is_survey", "power_w",
            "length_m", "sample_s", "capable", "task_s", "task_wh", "join_m", "speed_class", "class_speed",
        ):
            a, b = getattr(self, name), getattr(other, name)
            if a.shape != b.shape or not np.allclose(a, b, rtol=rtol, atol=atol):
                diffs.append(f"{name} differs")
        if not diffs and not all(np.allclose(a, b, rtol=rtol, atol=atol) for a, b in zip(self.costs, other.costs, strict=True)):
            diffs.append("costs differ")
        if abs(self.comm_s - other.comm_s) > atol:
            diffs.append("comm_s differs")
        if self.blocked != other.blocked:
            diffs.append(f"blocked: {sorted(self.blocked)} != {sorted(other.blocked)}")
        return diffs

    # -- builders --------------------------------------------------------------------------------
    @classmethod
    def from_instance(cls, inst: Instance, stop_at: float | None = None) -> FleetModel:
        """The model of a compiled mission. `stop_at` (time.perf_counter()): the distance matrix,
        most of the time this takes (0.2 s at 500 tasks, 0.5-1 s at 1,000 on a loaded machine), is
        abandoned then, with `ModelTimeout`, so a short time limit is kept."""
        loc_names = list(inst.locations)
        index = {name: i for i, name in enumerate(loc_names)}
        vids = list(inst.active_vehicles)
        vs = [inst.vehicles[v] for v in vids]
        tasks = list(inst.tasks.values())
        parked = {index[info.start] for info in inst.vehicles.values() if not info.available}
        return cls(
            vehicle_ids=vids,
            speed=np.array([v.speed for v in vs], dtype=float),
            battery_wh=np.array([v.battery_wh for v in vs], dtype=float),
            wh_per_m=np.array([v.move_wh_per_m for v in vs], dtype=float),
            start=np.array([index[v.start] for v in vs], dtype=np.int64),
            depot=np.array([index[v.depot] for v in vs], dtype=np.int64),
            payloads=[frozenset(v.payloads) for v in vs],
            loc_names=loc_names,
            **(_sea_distances(inst, loc_names, vids) if inst.sea is not None else _distances(inst, loc_names, stop_at)),
            task_ids=[t.id for t in tasks],
            is_survey=np.array([t.is_survey for t in tasks], dtype=bool),
            task_payload=[t.payload for t in tasks],
            power_w=np.array([t.power_w for t in tasks], dtype=float),
            length_m=np.array([t.length_m if t.is_survey else 0.0 for t in tasks], dtype=float),
            sample_s=np.array([0.0 if t.is_survey else t.sample_s for t in tasks], dtype=float),
            task_locs=[tuple(index[x] for x in t.locs) for t in tasks],
            comm_s=float(inst.communicate_s),
            blocked=frozenset(parked - {index[v.start] for v in vs}),
            join_m=np.array([_join_m(t.is_survey, t.payload) for t in tasks], dtype=float),
            popup_s=dune_timing.POPUP_STEP_S,
            popup_after_m=dune_timing.POPUP_AFTER_M,
        )

    @classmethod
    def from_up_problem(cls, problem: Any, names: dict[str, tuple[str, str]] | None = None) -> FleetModel:
        """Rebuild the model from a problem made by `pddl_problem.encode` (its initial state).

        `names` maps PDDL object names to (kind, mission id) as `Encoding.names` does; without it
        the model's ids are the PDDL object names.
        """

        def ident(obj: Any) -> str:
            if names is not None and obj.name in names:
                return names[obj.name][1]
            return obj.name

        def objs(type_name: str) -> list[Any]:
            try:
                return list(problem.objects(problem.user_type(type_name)))
            except Exception:  # noqa: BLE001 - a problem without that type has no such objects
                return []

        locs, vehs, tasks = objs("location"), objs("vehicle"), objs("task")
        li = {o.name: i for i, o in enumerate(locs)}
        vi = {o.name: i for i, o in enumerate(vehs)}
        ti = {o.name: i for i, o in enumerate(tasks)}
        V, T, L = len(vehs), len(tasks), len(locs)
        speed, battery, wpm = np.zeros(V), np.zeros(V), np.zeros(V)
        start, depot = np.zeros(V, dtype=np.int64), np.zeros(V, dtype=np.int64)
        has: list[set[str]] = [set() for _ in range(V)]
        dist = np.zeros((L, L))
        desc: dict[int, tuple[str, str]] = {}  # task -> (phenomenon, payload) object names
        phen_locs: dict[str, list[int]] = {}
        survey = np.zeros(T, dtype=bool)
        length, sample_s = np.zeros(T), np.zeros(T)
        pay_power: dict[str, float] = {}
        free: set[int] = set()
        comm = 60.0
        pay_ident: dict[str, str] = {}

        def num(x: Any) -> float:
            return float(x.constant_value())

        for key, val in problem.explicit_initial_values.items():
            fname = key.fluent().name
            args = [a.object() for a in key.args]
            a = [o.name for o in args]
            if fname == "dist":
                dist[li[a[0]], li[a[1]]] = num(val)
            elif fname == "communicate-duration":
                comm = num(val)
            elif fname == "payload-wh-per-s":
                pay_power[a[0]] = num(val) * 3600.0
                pay_ident[a[0]] = ident(args[0])
            elif not val.is_bool_constant():
                x = num(val)
                if fname == "speed":
                    speed[vi[a[0]]] = x
                elif fname == "battery-level":
                    battery[vi[a[0]]] = x
                elif fname == "move-wh-per-m":
                    wpm[vi[a[0]]] = x
                elif fname == "survey-length":
                    length[ti[a[0]]] = x
                elif fname == "sample-duration":
                    sample_s[ti[a[0]]] = x
            elif not val.bool_constant_value():
                continue
            elif fname == "at":
                start[vi[a[0]]] = li[a[1]]
            elif fname == "base":
                depot[vi[a[0]]] = li[a[1]]
            elif fname == "has":
                has[vi[a[0]]].add(a[1])
                pay_ident.setdefault(a[1], ident(args[1]))
            elif fname == "task-desc":
                desc[ti[a[0]]] = (a[1], a[2])
                pay_ident.setdefault(a[2], ident(args[2]))
            elif fname == "at-phen":
                phen_locs.setdefault(a[0], []).append(li[a[1]])
            elif fname == "survey-task":
                survey[ti[a[0]]] = True
            elif fname == "free":
                free.add(li[a[0]])
        task_locs: list[tuple[int, ...]] = []
        payload_of: list[str] = []
        power = np.zeros(T)
        for t in range(T):
            x, p = desc[t]
            pl = phen_locs.get(x, [])
            task_locs.append(tuple(pl[:2]) if survey[t] else tuple(pl[:1]))
            payload_of.append(pay_ident.get(p, p))
            power[t] = pay_power.get(p, 0.0)
        dist = np.maximum(dist, dist.T)
        np.fill_diagonal(dist, 0.0)
        occupied = set(range(L)) - free
        return cls(
            vehicle_ids=[ident(o) for o in vehs],
            speed=speed,
            battery_wh=battery,
            wh_per_m=wpm,
            start=start,
            depot=depot,
            payloads=[frozenset(pay_ident.get(p, p) for p in s) for s in has],
            loc_names=[ident(o) for o in locs],
            dist=dist,
            task_ids=[ident(o) for o in tasks],
            is_survey=survey,
            task_payload=payload_of,
            power_w=power,
            length_m=np.where(survey, length, 0.0),
            sample_s=np.where(survey, 0.0, sample_s),
            task_locs=task_locs,
            comm_s=comm,
            blocked=frozenset(occupied - {int(s) for s in start}),
            join_m=np.array([_join_m(bool(survey[t]), payload_of[t]) for t in range(T)], dtype=float),
            popup_s=dune_timing.POPUP_STEP_S,
            popup_after_m=dune_timing.POPUP_AFTER_M,
        )


def speed_classes(speed: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """((V,) class of each vehicle, (C,) each class's speed): the fleet's speeds cut into at most
    `n_classes` runs of neighbouring speeds, each charged at its fastest, the cut that overcharges
    the fleet's PopUps least (sum over vehicles of class speed / own speed - 1, by dynamic
    programming over the sorted distinct speeds; every distinct speed its own class when it can)."""
    if speed.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(1)
    u, count = np.unique(speed, return_counts=True)  # ascending
    S = len(u)
    k = min(n_classes, S)
    if k == S:
        return np.searchsorted(u, speed).astype(np.int64), u.astype(float)

    def over(i: int, j: int) -> float:  # speeds u[i..j] charged at u[j]
        return float(np.sum(count[i : j + 1] * (u[j] / u[i : j + 1] - 1.0)))

    # best[c][j]: least overcharge of u[0..j] in c + 1 runs; cut[c][j]: where its last run starts
    best = [[over(0, j) for j in range(S)]]
    cut = [[0] * S]
    for c in range(1, k):
        row, at = [math.inf] * S, [0] * S
        for j in range(c, S):
            for i in range(c, j + 1):
                x = best[c - 1][i - 1] + over(i, j)
                if x < row[j]:
                    row[j], at[j] = x, i
        best.append(row)
        cut.append(at)
    tops, j = [], S - 1
    for c in range(k - 1, -1, -1):
        tops.append(j)
        j = cut[c][j] - 1
    tops.reverse()  # the index in u of each class's fastest speed
    class_speed = u[tops].astype(float)
    return np.searchsorted(class_speed, speed).astype(np.int64), class_speed


def _join_m(is_survey: bool, payload: str) -> float:
    """A task's loiter run-out: samples loiter, but not for data already on board (held)."""
    return 0.0 if is_survey or payload.startswith(HELD_PAYLOAD_PREFIX) else dune_timing.LOITER_JOIN_M


# Within PLANAR_MAX_M of the mission's frame centre (an azimuthal equidistant projection, whose
# scale is off by about (r / R)^2 / 6: 4e-7 at 10 km) distances come from the plane, ~100 times
# faster than geodesics (1,436 places: 0.02 s against 0.5-3 s), measured within 2.5e-8 of the
# geodesic on t1000v30; `dist` is that less PLANAR_REL, `dist_high` more PLANAR_REL and PLANAR_ABS_M.
PLANAR_MAX_M = 10_000.0
PLANAR_REL = 2e-6
PLANAR_ABS_M = 1e-3


def _distances(inst: Instance, names: list[str], stop_at: float | None) -> dict[str, np.ndarray]:
    """`dist` (never more than the geodesic distance) and `dist_high` (never less) between places."""
    if stop_at is not None and time.perf_counter() > stop_at:
        raise ModelTimeout(f"no time left to measure the distances between {len(names)} places")
    lonlat = [inst.locations[n].lonlat for n in names]
    xy = inst.frame.to_xy_array(lonlat)
    if len(xy) and float(np.hypot(xy[:, 0], xy[:, 1]).max()) <= PLANAR_MAX_M:
        plane = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        low = plane * (1.0 - PLANAR_REL)  # a plane's distances scaled: the triangle inequality holds
        high = plane * (1.0 + PLANAR_REL) + PLANAR_ABS_M
        np.fill_diagonal(high, 0.0)
        return {"dist": low, "dist_high": high}
    exact = _distance_matrix(lonlat, stop_at)
    return {"dist": exact, "dist_high": exact}


def _sea_distances(inst: Instance, names: list[str], vids: list[str]) -> dict[str, Any]:
    """The chart's ways: per depth class, metres (a little more, as the plane's distances above);
    `dist`, the shortest of the classes, for the bound; `dist_high` the longest, for what knows no
    classes."""
    sea = inst.sea
    assert sea is not None
    highs = [sea.matrix(k, names) * (1.0 + PLANAR_REL) + PLANAR_ABS_M for k in range(len(sea.depths))]
    for h in highs:
        np.fill_diagonal(h, 0.0)
    low = np.minimum.reduce([sea.matrix(k, names) for k in range(len(sea.depths))]) * (1.0 - PLANAR_REL)
    return {
        "dist": low,
        "dist_high": np.maximum.reduce(highs),
        "class_dist_high": highs,
        "depth_class": np.array([sea.klass(inst.vehicles[v].min_depth) for v in vids], dtype=np.int64),
    }


PAIRS_PER_THREAD = 50_000  # below this many pairs a second thread costs more than it saves
PAIRS_PER_CHUNK = 40_000  # with a deadline, it is looked at after each this many pairs (~30 ms)


class ModelTimeout(TimeoutError):
    """The model was not built by its deadline."""


def _distance_matrix(lonlats: list[tuple[float, float]], stop_at: float | None = None) -> np.ndarray:
    """All-pairs geodesic distances (WGS84), vectorised pyproj calls.

    pyproj's `Geod.inv` releases the GIL, so a large matrix (264k pairs, ~0.15 s at 500 tasks)
    is split between two threads and takes about half the time on two cores. With `stop_at`
    (time.perf_counter()) each thread works in chunks and gives up once it has passed:
    `ModelTimeout`.
    """
    from ...geo import GEOD

    n = len(lonlats)
    if n == 0:
        return np.zeros((0, 0))
    lon = np.array([p[0] for p in lonlats], dtype=float)
    lat = np.array([p[1] for p in lonlats], dtype=float)
    i, j = np.triu_indices(n, 1)
    out = np.zeros((n, n))
    if not i.size:
        return out
    d = np.empty(i.size)

    late = threading.Event()

    def part(a: int, b: int) -> None:
        step = max(1, b - a) if stop_at is None else PAIRS_PER_CHUNK
        for c in range(a, b, step):
            if stop_at is not None and (late.is_set() or time.perf_counter() > stop_at):
                late.set()
                return
            e = min(b, c + step)
            d[c:e] = GEOD.inv(lon[i[c:e]], lat[i[c:e]], lon[j[c:e]], lat[j[c:e]])[2]

    if i.size < 2 * PAIRS_PER_THREAD:
        part(0, i.size)
    else:
        half = i.size // 2
        other = threading.Thread(target=part, args=(half, i.size), name="distance-matrix", daemon=True)
        other.start()
        part(0, half)
        other.join()
    if late.is_set():
        raise ModelTimeout(f"the distance matrix of {n} places was not done in time")
    out[i, j] = d
    out[j, i] = d
    return out
