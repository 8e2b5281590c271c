"""The app's `FleetProvider`: the simulated fleet always, real vehicles when there is an IMC link."""

from __future__ import annotations

import math
from typing import Any

from ..models.execution import PreflightReport
from ..models.mission import Mission
from ..models.plan import PlanDocument
from . import preflight
from .fleet import Fleet, FleetKind, FleetOptions
from .imc_fleet import ImcFleet
from .imc_link import ImcLink
from .sea import SEA_STATES, Sea
from .simulator import DEFAULT_DT_S, FleetSimulator

MAX_TIME_SCALE = 10_000.0


class Fleets:
    def __init__(self, link: ImcLink | None = None) -> None:
        self.link = link

    def kinds(self) -> set[FleetKind]:
        return {"sim", "imc"} if self.link is not None else {"sim"}

    @staticmethod
    def _check(options: FleetOptions) -> None:
        if not (0 < options.time_scale <= MAX_TIME_SCALE) or not math.isfinite(options.time_scale):
            raise ValueError(f"time_scale must be in (0, {MAX_TIME_SCALE:g}]")
        if options.kind == "sim" and options.sea not in SEA_STATES:
            raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}")
        if options.padding_s < 0:
            raise ValueError("padding_s must be >= 0")

    def _link(self) -> ImcLink:
        if self.link is None:
            raise ValueError("no IMC link: set PIERSIDE_IMC_PEERS to command real vehicles")
        return self.link

    def create(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> Fleet:
        self._check(options)
        if options.kind == "imc":
            return ImcFleet(plan, mission, options, self._link())
        return FleetSimulator(plan, mission, sea=Sea(options.sea, options.seed), seed=options.seed,
                              timed=options.timed, padding_s=options.padding_s, dt=DEFAULT_DT_S)

    async def preflight(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> PreflightReport:
        """The pre-flight checklist of a dispatch to real vehicles (`preflight.check`); BindingError
        for bindings that cannot be checked, ValueError without an IMC link."""
        return await preflight.check(plan, mission, options, self._link())

    def restore(self, snapshot: dict[str, Any], plans: list[tuple[PlanDocument, Mission]],
                options: FleetOptions) -> Fleet:
        self._check(options)
        try:
            if options.kind == "imc":
                return ImcFleet.restore(snapshot, plans, options, self._link())
            return FleetSimulator.restore(snapshot, plans, sea=Sea(options.sea, options.seed), seed=options.seed,
                                          dt=DEFAULT_DT_S)
        except (KeyError, TypeError, IndexError) as e:  # a snapshot of another version or a damaged one
            raise ValueError(f"the fleet's snapshot cannot be read: {type(e).__name__}: {e}") from e
