"""The PDDL texts of any plan: the domain, the mission's problem, the plan in `t: (A args) [d]` form.

LPG-TD's plans come with their own texts; for other engines the same texts are written from the
plan document, so an operator can feed any plan to a PDDL validator.
"""

from __future__ import annotations

from ..models.mission import Mission
from ..models.plan import PlanDocument
from .instance import compile_mission
from .pddl_problem import encode


def pddl_texts(mission: Mission, plan: PlanDocument) -> dict[str, str]:
    inst = compile_mission(mission)
    enc = encode(inst)
    domain, problem = enc.texts()
    out = {"domain": domain, "problem": problem}
    if plan.status == "solved":
        pddl = {(kind, ident): name for name, (kind, ident) in enc.names.items()}

        def n(kind: str, ident: str | None) -> str:
            return pddl[(kind, ident or "")]

        lines = []
        for s in sorted(plan.steps, key=lambda s: (s.start_s, s.vehicle)):
            v = n("vehicle", s.vehicle)
            if s.action == "move":
                args = [v, n("location", s.from_), n("location", s.to)]
            elif s.action == "communicate":
                args = [v, n("task", s.task), n("location", s.from_)]
            else:
                t = inst.tasks[s.task or ""]
                common = [v, n("task", t.id), n("phenomenon", t.id), n("payload", t.payload)]
                locs = [s.from_, s.to] if s.action == "survey" else [s.from_]
                args = common + [n("location", x) for x in locs]
            lines.append(f"{s.start_s:.3f}: ({s.action} {' '.join(args)}) [{s.duration_s:.3f}]")
        out["plan"] = "\n".join(lines) + "\n"
    return out
