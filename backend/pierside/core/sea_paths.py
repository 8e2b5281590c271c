"""The ways between a compiled mission's places, one set per depth class of its vehicles.

Every engine reads these lengths (through `Instance.move_m` and the fleet model's matrices), the
decoder writes these ways into the plan's move steps, and the bound reads the shortest of the
classes, so it stays a bound. A vehicle's class is its `min_depth_m`: vehicles that need the same
water share one graph (most fleets have one or two classes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .chart import Chart
from .geo import LocalFrame, LonLat
from .seagraph import Routes

# a way that does not exist, in metres: finite so that no engine meets inf - inf
NO_WAY_M = 1.0e7


@dataclass
class SeaPaths:
    chart: Chart
    frame: LocalFrame
    names: list[str]
    depths: list[float]  # one per class, ascending
    index: dict[str, int] = field(init=False)
    routes: list[Routes] = field(init=False)

    def __post_init__(self) -> None:
        self.index = {n: i for i, n in enumerate(self.names)}
        self.routes = []
        self._xy = np.zeros((len(self.names), 2))

    @classmethod
    def build(cls, chart: Chart, frame: LocalFrame, places: dict[str, LonLat], depths: list[float],
              stop_at: float | None = None) -> SeaPaths:
        """Raises `seagraph.RoutesTimeout` once past `stop_at` (time.perf_counter())."""
        sp = cls(chart, frame, list(places), sorted(set(depths)) or [0.0])
        sp._xy = frame.to_xy_array([places[n] for n in sp.names])
        for d in sp.depths:
            graph = chart.graph(d, chart.margin_m)
            sp.routes.append(graph.all_pairs(sp._xy, stop_at))
        return sp

    def klass(self, min_depth: float) -> int:
        d = round(float(min_depth), 3)
        return next(i for i, x in enumerate(self.depths) if round(x, 3) == d)

    def m(self, k: int, a: str, b: str) -> float:
        """Metres of the way a -> b for class k, NO_WAY_M when there is none."""
        d = float(self.routes[k].dist[self.index[a], self.index[b]])
        return d if math.isfinite(d) else NO_WAY_M

    def reachable(self, k: int, a: str, b: str) -> bool:
        return math.isfinite(float(self.routes[k].dist[self.index[a], self.index[b]]))

    def way(self, k: int, a: str, b: str) -> list[LonLat] | None:
        w = self.routes[k].way(self.index[a], self.index[b])
        return None if w is None else [self.frame.to_lonlat(p) for p in w]

    def matrix(self, k: int, names: list[str]) -> np.ndarray:
        """(L, L) metres between `names` for class k (NO_WAY_M where there is no way)."""
        idx = np.array([self.index[n] for n in names], dtype=np.int64)
        d = self.routes[k].dist[np.ix_(idx, idx)]
        return np.where(np.isfinite(d), d, NO_WAY_M)

    def common(self, a: str, b: str) -> float:
        """The longest of the classes' ways (one metric for engines that know no classes)."""
        return max(self.m(k, a, b) for k in range(len(self.depths)))

