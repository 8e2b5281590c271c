"""Benchmark missions with a chart: the generated Leixões missions, 20 keep-out areas, the APDL soundings.

The keep-out areas are rotated rectangles of 20-90 m by 10-40 m placed in the open water between the tasks
(never over a task or a depot); the depth is DUNE's 13,137 APDL soundings of Leixões
(../shared/dune/etc/simulation/bathymetry-apdl.ini), which cover the harbour end of the
benchmark's sea; every vehicle needs `MIN_DEPTH_M` of water. Tasks the chart would forbid
outright (a point in water too shallow, an area mostly so) are replaced by the next ones the
generator draws, so a mission of N tasks keeps N tasks.

    python bench/chart_missions.py 200 10 1 > m.json
"""

from __future__ import annotations

import json
import math
import random
import sys
from pathlib import Path
from typing import Any

from missions import AREA_M, _lonlat, generate

ROOT = Path(__file__).resolve().parents[1]
APDL = ROOT.parent / "shared" / "dune" / "etc" / "simulation" / "bathymetry-apdl.ini"
MIN_DEPTH_M = 2.0
N_ZONES = 20


def soundings() -> list[tuple[float, float, float]]:
    from pierside.core.depth_import import dune_bathymetry

    return dune_bathymetry(APDL.read_text())


def charted(n_tasks: int, n_vehicles: int, seed: int = 1, *, tight: bool = False, name: str | None = None,
            zones: int = N_ZONES) -> dict[str, Any]:
    from shapely.geometry import Point, Polygon, shape

    from pierside.core.chart import Chart
    from pierside.core.geo import LocalFrame
    from pierside.models.mission import Mission

    base = generate(int(n_tasks * 1.3) + 5, n_vehicles, seed, tight=False, name=name)
    rng = random.Random(f"pierside-chart-{n_tasks}-{n_vehicles}-{seed}")
    base["depth"] = {"soundings": soundings(), "source": "APDL soundings of Leixoes, from LSTS DUNE (EUPL v1.1)"}
    for v in base["vehicles"]:
        v["min_depth_m"] = MIN_DEPTH_M
    m = Mission.model_validate({**base, "tasks": []})
    frame = LocalFrame.around(v.depot for v in m.vehicles)
    chart = Chart.of(m, frame)
    ok = []
    for t in base["tasks"]:
        if t["type"] == "sample":
            if chart.too_shallow(frame.to_xy(t["point"]), MIN_DEPTH_M) is None:
                ok.append(t["id"])
        else:
            area = frame.geom_to_xy(shape(t["area"]))
            rest, _ = chart.workable(area, MIN_DEPTH_M)
            if rest.area > 0.5 * area.area:
                ok.append(t["id"])
    keep = set(ok[:n_tasks])
    base["tasks"] = [t for t in base["tasks"] if t["id"] in keep]
    clear_deg = 8.0 / 111_000.0  # a zone keeps 8 m from every task and depot
    taken = [shape(t["area"]).buffer(clear_deg) if t["type"] == "survey" else Point(t["point"]).buffer(clear_deg)
             for t in base["tasks"]]
    taken += [Point(v["depot"]).buffer(3 * clear_deg) for v in base["vehicles"]]
    taken += [Point(v["position"]).buffer(3 * clear_deg) for v in base["vehicles"] if v.get("position")]
    keep_out = []
    for _ in range(10_000):
        if len(keep_out) >= zones:
            break
        w, h = rng.uniform(15, 90), rng.uniform(8, 40)
        cx, cy = rng.uniform(100, AREA_M - 100), rng.uniform(100, AREA_M - 100)
        a = rng.uniform(0, math.pi)
        ring = [_lonlat(cx + dx * math.cos(a) - dy * math.sin(a), cy + dx * math.sin(a) + dy * math.cos(a))
                for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2), (-w / 2, -h / 2))]
        poly = Polygon(ring)
        if any(poly.intersects(t) for t in taken):
            continue
        taken.append(poly.buffer(clear_deg))
        keep_out.append({"id": f"zone-{len(keep_out) + 1}", "reason": rng.choice(("moored ship", "dredging", "divers",
                                                                                   "fish farm", "wreck")),
                         "area": {"type": "Polygon", "coordinates": [ring]}})
    base["keep_out"] = keep_out
    if tight:
        from missions import _tighten

        _tighten(base)
    return base


if __name__ == "__main__":
    n, v, s = (int(x) for x in (sys.argv[1:4] + ["20", "3", "1"][len(sys.argv[1:4]) :]))
    json.dump(charted(n, v, s), sys.stdout)
