"""The fleets an execution can run on: here the simulated one (kind "sim").

`Fleets` is the `fleet.FleetProvider` the app hands to the executive. The IMC link's provider
(`Fleets(link)`, with kind "imc" too) lives on its own branch and takes this module's place when
merged; without a link there is only the simulator.
"""

from __future__ import annotations

import math
from typing import Any

from ..models.mission import Mission
from ..models.plan import PlanDocument
from .fleet import Fleet, FleetKind, FleetOptions
from .sea import SEA_STATES, Sea
from .simulator import DEFAULT_DT_S, FleetSimulator

MAX_TIME_SCALE = 10_000.0


class Fleets:
    def __init__(self, link: object | None = None) -> None:
        self.link = link  # the IMC link (its own branch); unused by the simulator

    def kinds(self) -> set[FleetKind]:
        return {"sim"}

    @staticmethod
    def _check(options: FleetOptions) -> None:
        if options.kind != "sim":
            raise ValueError(f"fleet {options.kind!r} is not available on this server")
        if not (0 < options.time_scale <= MAX_TIME_SCALE) or not math.isfinite(options.time_scale):
            raise ValueError(f"time_scale must be in (0, {MAX_TIME_SCALE:g}]")
        if options.sea not in SEA_STATES:
            raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}")
        if options.padding_s < 0:
            raise ValueError("padding_s must be >= 0")

    def create(self, plan: PlanDocument, mission: Mission, options: FleetOptions) -> Fleet:
        self._check(options)
        return FleetSimulator(plan, mission, sea=Sea(options.sea, options.seed), seed=options.seed,
                              timed=options.timed, padding_s=options.padding_s, dt=DEFAULT_DT_S)

    def restore(self, snapshot: dict[str, Any], plans: list[tuple[PlanDocument, Mission]],
                options: FleetOptions) -> Fleet:
        self._check(options)
        try:
            return FleetSimulator.restore(snapshot, plans, sea=Sea(options.sea, options.seed), seed=options.seed,
                                          dt=DEFAULT_DT_S)
        except (KeyError, TypeError, IndexError) as e:  # a snapshot of another version or a damaged one
            raise ValueError(f"the simulator's snapshot cannot be read: {type(e).__name__}: {e}") from e
