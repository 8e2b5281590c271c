"""What the routing peers (OR-Tools, PyVRP) build alike from the fleet engine's model.

Both see a mission as nodes: the V vehicles' starts, then their V ends, then one node per way a
task can be flown (a sample: one; a survey: two orientations, of which exactly one is visited).
Both leave a mission early the same way: nothing to do, or a task no vehicle can do at all.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import time
from dataclasses import dataclass

import numpy as np

from ..instance import Instance
from .base import EngineResult, ProgressFn
from .fleet.model import FleetModel


class RoutingPeer:
    """What both routing peers are alike as engines: a probe that imports their package, and a
    solve that answers whatever happens (the engine protocol: answer, never raise)."""

    name: str
    description: str
    label: str  # the solver's name in words
    modules: tuple[str, ...]  # what the probe imports; the first is the distribution whose version is said
    proves_unsolvable = False

    def probe(self) -> tuple[bool, str]:
        try:
            for mod in self.modules:
                importlib.import_module(mod)
            version = importlib.metadata.version(self.modules[0])
        except Exception as e:  # noqa: BLE001 - any failure to load is "cannot run here", said
            return False, f"{self.label} is not installed: {e}"
        return True, f"{self.label} {version}"

    def solve(self, inst: Instance, time_limit_s: float, on_progress: ProgressFn | None = None) -> EngineResult:
        t0 = time.perf_counter()
        try:
            m, answer = model_or_answer(inst, time.perf_counter() - t0)
            if answer is not None:
                return answer
            return self._solve(m, peer_nodes(m), float(time_limit_s), on_progress, t0)
        except Exception as e:  # noqa: BLE001 - the protocol: answer, never raise
            return EngineResult("error", message=f"{self.label} peer failed: {type(e).__name__}: {e}")

    def _solve(self, m: FleetModel, nodes: PeerNodes, limit: float, on_progress: ProgressFn | None,
               t0: float) -> EngineResult:
        """The peer's own model and search, on the fleet model's nodes; `t0` is when the solve began."""
        raise NotImplementedError


@dataclass
class PeerNodes:
    node_in: np.ndarray  # (N,) the model's location a node is entered at
    node_out: np.ndarray  # (N,) ... and left from
    task: np.ndarray  # (N,) the model's task, -1 for starts and ends
    code: list[int]  # (N,) the fleet model's node id (2t + orientation), -1 for starts and ends
    groups: list[list[int]]  # per task: its nodes (one of them is visited)

    @property
    def n(self) -> int:
        return len(self.node_in)

    def leg(self, m: FleetModel, v: int) -> np.ndarray:
        """(N, N) metres charged vehicle v from node i's exit to node j's entry (`m.cost_of(v)`)."""
        return m.cost_of(v)[self.node_out[:, None], self.node_in[None, :]]


def peer_nodes(m: FleetModel) -> PeerNodes:
    V = m.n_vehicles
    ends = [int(m.start[v]) for v in range(V)] + [int(m.depot[v]) for v in range(V)]
    node_in, node_out = list(ends), list(ends)
    task, code = [-1] * (2 * V), [-1] * (2 * V)
    groups: list[list[int]] = []
    for t in range(m.n_tasks):
        group = []
        for o in (0, 1) if m.is_survey[t] else (0,):
            n = 2 * t + o
            group.append(len(node_in))
            node_in.append(int(m.node_in[n]))
            node_out.append(int(m.node_out[n]))
            task.append(t)
            code.append(n)
        groups.append(group)
    return PeerNodes(np.array(node_in), np.array(node_out), np.array(task), code, groups)


def model_or_answer(inst: Instance, elapsed_s: float) -> tuple[FleetModel, EngineResult | None]:
    """The mission's model, and the answer when there is nothing to route (no task, or a task
    no single vehicle can do: its diagnosis)."""
    m = FleetModel.from_instance(inst)
    if m.n_tasks == 0:
        return m, EngineResult("solved", [], first_plan_s=elapsed_s)
    bad = m.diagnose()
    if bad:
        return m, EngineResult("unsolvable", message="; ".join(why for _, why in bad))
    return m, None
