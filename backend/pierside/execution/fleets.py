"""The app's `FleetProvider`: the simulated fleet always, real vehicles when there is an IMC link."""

from __future__ import annotations

from typing import Any

from ..models.mission import Mission
from ..models.plan import PlanDocument
from .fleet import Fleet, FleetKind, FleetOptions
from .imc_fleet import ImcFleet
from .imc_link import ImcLink
from .sea import SEA_STATES, Sea
from .simulator import DEFAULT_DT_S, FleetSimulator


class Fleets:
    def __init__(self, link: ImcLink | None) -> None:
        self.link = link

    def kinds(self) -> set[FleetKind]:
        return {"sim", "imc"} if self.link is not None else {"sim"}

    def create(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> Fleet:
        if options.kind == "imc":
            if self.link is None:
                raise ValueError("no IMC link: set PIERSIDE_IMC_PEERS to command real vehicles")
            return ImcFleet(plan, mission, options, self.link)
        if options.sea not in SEA_STATES:
            raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}")
        return FleetSimulator(plan, mission, sea=Sea(options.sea, int(options.seed)), seed=int(options.seed),
                              timed=options.timed, padding_s=options.padding_s, dt=DEFAULT_DT_S)

    def restore(self, snapshot: dict[str, Any], plans: list[tuple[PlanDocument, Mission]],
                options: FleetOptions) -> Fleet:
        if options.kind == "imc":
            if self.link is None:
                raise ValueError("no IMC link to follow the vehicles with (PIERSIDE_IMC_PEERS is not set)")
            return ImcFleet.restore(snapshot, plans, options, self.link)
        raise ValueError("not resumable")
