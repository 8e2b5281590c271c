"""The fleet boundary: what the executive drives, whether the fleet is simulated or real.

Two implementations satisfy `Fleet`:

- `simulator.FleetSimulator` (kind "sim"): the kinematic fleet in a seeded sea, stepped forward
  by the executive's clock (`advance` runs simulation steps up to the target time);
- `imc_fleet.ImcFleet` (kind "imc"): vehicles running DUNE, followed from their IMC telemetry
  through the `imc_link.ImcLink` (`advance` folds in what the vehicles said since the last call).

The executive never asks which one it has: it calls `dispatch` once, then `advance` on every
tick, reads `drain_events`, the views and the records, and calls `switch_plan` (replan) and
`hold` (stop: `stopping` says what is not acknowledged), `emergency_abort` (the emergency), and before dispatching real vehicles
`preflight`. Times are fleet seconds since the execution started (plan time: a plan switched
in at t starts its t = 0 there); for real vehicles those are each vehicle's own clock (the
timestamps of its messages) since its dispatch, never our wall clock times a multiplier.

A `FleetProvider`, handed to the executive when the app is built, makes the fleet of a new
execution and rebuilds one from its snapshot after a restart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from ..models.mission import Mission
from ..models.plan import PlanDocument

FleetKind = Literal["sim", "imc"]


class DispatchError(Exception):
    """A vehicle refused its plan (PlanControl FAILURE) or never acknowledged it in time.

    `vehicle` is the plan's vehicle id, `system` the IMC system it is bound to (None on the
    simulated fleet) and `reason` the vehicle's own words, shown to the operator as they are.
    """

    def __init__(self, vehicle: str, reason: str, system: str | None = None) -> None:
        super().__init__(f"{vehicle}" + (f" ({system})" if system else "") + f": {reason}")
        self.vehicle = vehicle
        self.system = system
        self.reason = reason


class BindingError(ValueError):
    """A plan vehicle is not bound to a system, or bound to one that is not heard / is busy.

    `vehicle` names the plan vehicle; `conflict` is True for "not heard" and "runs another plan"
    (HTTP 409), False for a vehicle left unbound or bound to nothing valid (HTTP 422).
    """

    def __init__(self, vehicle: str, message: str, *, conflict: bool) -> None:
        super().__init__(message)
        self.vehicle = vehicle
        self.conflict = conflict


@dataclass(frozen=True, kw_only=True)
class FleetOptions:
    """How an execution runs, as the operator asked for it."""

    kind: FleetKind = "sim"
    time_scale: float = 60.0  # sim: simulated s per real s; imc: not used (the vehicles' clocks time it)
    seed: int = 1
    sea: str = "realistic"
    timed: bool = False
    padding_s: float = 0.0
    bindings: dict[str, str] = field(default_factory=dict)  # imc: plan vehicle -> IMC system name
    confirm_warnings: bool = False  # imc: the operator confirms the pre-flight warnings
    confirmed_by: str | None = None  # imc: who did


class Fleet(Protocol):
    """One execution's fleet. Not thread-safe: the executive calls it from its own task."""

    kind: FleetKind
    plan: PlanDocument  # the plan now executed (the latest switched in)
    mission: Mission
    records: dict[tuple[int, int], Any]  # (plan number, step index) -> simulator.StepRecord
    plans: list[dict[str, Any]]  # [{plan_id, mission_id, offset_s, ...}], one per plan switched in

    @property
    def t(self) -> float:
        """Fleet seconds since the execution started."""
        ...

    @property
    def done(self) -> bool:
        """Every vehicle finished its part (or stopped: battery empty, aborted)."""
        ...

    @property
    def failure(self) -> str | None:
        """What a vehicle reported when its plan failed (the execution is then `failed`), else None."""
        ...

    async def dispatch(self) -> None:
        """Send the current plan to the vehicles. DispatchError when one refuses or stays silent."""
        ...

    def advance(self, target_t: float, deadline: float) -> None:
        """Move the fleet's clock to `target_t` (sim: step; imc: fold in the telemetry received),
        giving up at `time.perf_counter()` >= `deadline` (the fleet then lags; `t` says where)."""
        ...

    def drain_events(self) -> list[dict[str, Any]]:
        """Step events since the last call: kind start | end | abandoned, vehicle, step, planned and
        actual times (see `simulator.FleetSimulator._event`)."""
        ...

    def drain_notices(self) -> list[dict[str, Any]]:
        """What the vehicles' link said since the last call, for the operator: dicts with `kind`
        (dispatched | dispatch_failed | plan_completed | plan_failed | vehicle_error |
        contact_lost | contact_regained | entity_missing), `vehicle`, `system`, `message`, `t_s`.
        The simulated fleet has none."""
        ...

    async def switch_plan(self, plan: PlanDocument, mission: Mission, vehicles: set[str] | None = None,
                          home: bool = False) -> None:
        """Go on with a new plan from where every vehicle (or only `vehicles`: the others go on with
        their parts) is; its t = 0 is now. `home`: one vehicle's way home, the fleet's plan and
        mission stay the ones before. ValueError, with nothing changed, when the fleet cannot follow
        it; DispatchError when a vehicle refuses it."""
        ...

    async def hold(self, vehicles: set[str] | None = None) -> None:
        """Stop: the named vehicles (all when None) stop their plan where they are (imc: every STOP
        sent at once; their parts end in the records before the STOPs go)."""
        ...

    def stopping(self) -> dict[str, str]:
        """Stops sent and not acknowledged yet, or never (vehicle -> words); {} on the simulator."""
        ...

    async def emergency_abort(self, vehicles: set[str] | None = None) -> dict[str, str]:
        """The emergency (imc: IMC Abort: the vehicle stops and surfaces) for the named vehicles (all
        when None); per vehicle, what came of it in words."""
        ...

    async def preflight(self) -> Any:
        """imc: the pre-flight checklist (`models.execution.PreflightReport`) of the plan and the
        bindings, from the vehicles' own messages; None for a fleet with nothing to check."""
        ...

    def drain_alerts(self) -> list[dict[str, Any]]:
        """Alerts since the last call, for the operator at once: {vehicle, message, threshold_s} (imc: a
        part failed, a contact lost past its threshold)."""
        ...

    def clocks(self) -> dict[str, dict[str, Any]]:
        """imc: each plan vehicle's clock ({system, rate, offset_s, dispatched_at, t_s}); {} otherwise."""
        ...

    def vehicle_views(self) -> dict[str, dict[str, Any]]: ...
    def delivered(self) -> set[str]: ...
    def held(self) -> dict[str, set[str]]: ...
    def lonlat(self, vehicle: str) -> tuple[float, float]: ...
    def battery_wh(self, vehicle: str) -> float: ...
    def discrepancy(self) -> list[dict[str, Any]]: ...
    def progress(self) -> dict[str, Any]: ...
    def planned_makespan(self) -> float: ...
    def actual_makespan(self) -> float: ...
    def predict(self, factors: dict[str, float] | None = None) -> dict[str, Any]: ...

    def snapshot(self) -> dict[str, Any]:
        """Everything needed to go on after a restart (`FleetProvider.restore`), JSON-able."""
        ...

    def fold_in(self, messages: list[dict[str, Any]]) -> bool:
        """After a restore: the messages stored after the snapshot it came from. True when the
        fleet takes them as what happened (real vehicles: they are kept, nothing stored is lost);
        False when it will say them again as it runs on (the simulator: they are dropped)."""
        ...


class FleetProvider(Protocol):
    """Makes fleets for the executive (the app builds it with the IMC link, when there is one)."""

    def kinds(self) -> set[FleetKind]: ...

    def create(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> Fleet:
        """A new fleet for `plan`; BindingError for bindings that do not fit (imc), ValueError for
        options out of range."""
        ...

    async def preflight(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> Any:
        """imc: the pre-flight checklist of a dispatch (`models.execution.PreflightReport`), nothing
        dispatched; BindingError for bindings that cannot be checked."""
        ...

    def restore(self, snapshot: dict[str, Any], plans: list[tuple[PlanDocument, Mission]],
                options: FleetOptions) -> Fleet:
        """The fleet of an execution that ran when the server stopped, from its last snapshot and
        its plans (in the order they were switched in). ValueError when it cannot go on."""
        ...
