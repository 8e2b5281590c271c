"""Generated benchmark missions like the paper's: LAUVs off Leixões, Porto.

A 2 km x 2 km area of sea west of the port of Leixões (around lon -8.70, lat 41.18), a row of
depots on the pier, a heterogeneous fleet of LAUVs (speed, battery, propulsion power, payload
sets drawn from sidescan / multibeam / edgetech / camera / ctd; some already out at sea), and a
mix of small survey rectangles (sonar) and sample contacts (camera, ctd).

Everything is deterministic in (tasks, vehicles, seed). `tight=True` gives each vehicle a
battery just enough for a simple plan (sweep-by-bearing assignment, 2-opt routes) plus 5 %:
the mission is then solvable, but a plan that moves work towards the fastest vehicles runs out.

    python bench/missions.py 20 3 1 > m.json     # one mission as JSON
"""

from __future__ import annotations

import json
import math
import random
import sys
from typing import Any

# the sea west of Leixões: the area is [LON0, LON0 + 2 km] x [LAT0, LAT0 + 2 km]
LAT0 = 41.168
LON0 = -8.724
M_PER_DEG_LAT = 111_132.0
M_PER_DEG_LON = 111_320.0 * math.cos(math.radians(41.178))
AREA_M = 2000.0
# the pier: depots in a row along it, 25 m apart, at the area's eastern edge
PIER = (-8.6985, 41.1845)
PIER_STEP_M = 25.0

PAYLOADS = ("sidescan", "multibeam", "edgetech", "camera", "ctd")
SURVEY_PAYLOADS = ("sidescan", "multibeam", "edgetech")
SAMPLE_PAYLOADS = ("camera", "ctd")
FLEET_NAMES = ("lauv-xplore", "lauv-noptilus", "lauv-seacon", "lauv-arpao", "lauv-xtreme")

# name -> (tasks, vehicles, seed, tight)
SUITE: dict[str, tuple[int, int, int, bool]] = {
    "t20v3-s1": (20, 3, 1, False),
    "t20v3-s2": (20, 3, 2, False),
    "t20v3-s3": (20, 3, 3, False),
    "t20v3-tight": (20, 3, 4, True),
    "t50v5": (50, 5, 1, False),
    "t50v5-tight": (50, 5, 2, True),
    "t100v8": (100, 8, 1, False),
    "t100v8-tight": (100, 8, 2, True),
    "t200v10": (200, 10, 1, False),
}
QUICK = ("t20v3-s1", "t20v3-tight", "t50v5")
# small enough for an exact optimum (bench/exact.py) to calibrate the bound and the search
CALIBRATION: dict[str, tuple[int, int, int, bool]] = {
    "t8v2": (8, 2, 1, False),
    "t10v3": (10, 3, 1, False),
    "t12v3": (12, 3, 2, False),
}


def _lonlat(x: float, y: float) -> list[float]:
    """Metres east/north of the area's south-west corner -> [lon, lat]."""
    return [round(LON0 + x / M_PER_DEG_LON, 7), round(LAT0 + y / M_PER_DEG_LAT, 7)]


def _pier_xy() -> tuple[float, float]:
    return ((PIER[0] - LON0) * M_PER_DEG_LON, (PIER[1] - LAT0) * M_PER_DEG_LAT)


def generate(n_tasks: int, n_vehicles: int, seed: int = 1, *, tight: bool = False, name: str | None = None) -> dict[str, Any]:
    rng = random.Random(f"pierside-bench-{n_tasks}-{n_vehicles}-{seed}")
    px, py = _pier_xy()
    vehicles: list[dict[str, Any]] = []
    for i in range(n_vehicles):
        kit = set(rng.sample(PAYLOADS, rng.choice((2, 2, 3, 3, 4))))
        # every vehicle carries at least one sonar or one point sensor it can work with
        if not kit & set(SURVEY_PAYLOADS) and rng.random() < 0.7:
            kit.add(rng.choice(SURVEY_PAYLOADS))
        depot = _lonlat(px, py - i * PIER_STEP_M)
        v: dict[str, Any] = {
            "id": f"{FLEET_NAMES[i % len(FLEET_NAMES)]}-{i // len(FLEET_NAMES) + 1}",
            "depot": depot,
            "speed_mps": round(rng.uniform(1.0, 1.6), 2),
            "battery_wh": float(rng.choice((700, 800, 1000, 1200))),
            "move_w": float(rng.choice((12, 14, 16, 18))),
            "payloads": sorted(kit, key=PAYLOADS.index),
        }
        if i % 4 == 3:  # some vehicles are already out at sea
            v["position"] = _lonlat(rng.uniform(200, 1800), rng.uniform(200, 1800))
        vehicles.append(v)
    carried = {p for v in vehicles for p in v["payloads"]}
    surveys = [p for p in SURVEY_PAYLOADS if p in carried]
    samples = [p for p in SAMPLE_PAYLOADS if p in carried] or [p for p in PAYLOADS if p in carried]
    tasks: list[dict[str, Any]] = []
    placed: list[tuple[float, float, float]] = []  # (x, y, radius) of what is already there

    def free_spot(radius: float) -> tuple[float, float]:
        for _ in range(200):
            x, y = rng.uniform(radius + 30, AREA_M - radius - 30), rng.uniform(radius + 30, AREA_M - radius - 30)
            if math.hypot(x - px, y - py) < radius + 60:
                continue
            if all(math.hypot(x - a, y - b) > radius + r + 10 for a, b, r in placed):
                return x, y
        return x, y

    for k in range(n_tasks):
        if surveys and rng.random() < 0.4:
            w, h = rng.uniform(60, 200), rng.uniform(50, 160)
            cx, cy = free_spot(math.hypot(w, h) / 2)
            placed.append((cx, cy, math.hypot(w, h) / 2))
            ang = rng.uniform(0, math.pi)
            ca, sa = math.cos(ang), math.sin(ang)
            ring = []
            for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)):
                ring.append(_lonlat(cx + dx * ca - dy * sa, cy + dx * sa + dy * ca))
            ring.append(ring[0])
            tasks.append({"id": f"area-{k + 1}", "type": "survey", "payload": rng.choice(surveys),
                          "area": {"type": "Polygon", "coordinates": [ring]}})
        else:
            x, y = free_spot(5.0)
            placed.append((x, y, 5.0))
            t: dict[str, Any] = {"id": f"contact-{k + 1}", "type": "sample", "payload": rng.choice(samples),
                                 "point": _lonlat(x, y)}
            if rng.random() < 0.3:
                t["duration_s"] = float(rng.choice((30, 90, 120, 180)))
            tasks.append(t)
    mission = {
        "name": name or f"leixoes-t{n_tasks}-v{n_vehicles}-s{seed}{'-tight' if tight else ''}",
        "vehicles": vehicles,
        "tasks": tasks,
        "settings": {"communicate_s": 60, "sample_s": 60},
    }
    if tight:
        _tighten(mission)
    return mission


def _tighten(mission: dict[str, Any]) -> None:
    """Batteries = 1.05 x what a simple plan uses: sweep by bearing from the pier, 2-opt routes."""
    from pierside.core.instance import compile_mission
    from pierside.models.mission import Mission

    inst = compile_mission(Mission.model_validate(mission))
    vids = inst.active_vehicles
    px, py = _pier_xy()
    lon0, lat0 = LON0, LAT0

    def bearing(tid: str) -> float:
        lon, lat = inst.lonlat(inst.tasks[tid].locs[0])
        return math.atan2((lat - lat0) * M_PER_DEG_LAT - py, (lon - lon0) * M_PER_DEG_LON - px)

    load = {v: 0.0 for v in vids}
    routes: dict[str, list[str]] = {v: [] for v in vids}
    for tid in sorted(inst.tasks, key=bearing):
        cap = [v for v in vids if inst.capable(v, tid)]
        v = min(cap, key=lambda c: (load[c], c))
        routes[v].append(tid)
        load[v] += inst.round_trip(v, tid)[0]
    for v in vids:
        seq = _two_opt(inst, v, routes[v])
        wh = _route_wh(inst, v, seq)
        if seq:
            mission_v = next(x for x in mission["vehicles"] if x["id"] == v)
            mission_v["battery_wh"] = round(1.05 * wh + 1.0, 1)


def _walk(inst: Any, v: str, seq: list[str]) -> list[tuple[str, str]]:
    """(entry, exit) per task: surveys flown whichever way is shorter from where the vehicle is."""
    here, out = inst.vehicles[v].start, []
    for tid in seq:
        locs = inst.tasks[tid].locs
        a, b = locs[0], locs[-1]
        if inst.dist(here, b) < inst.dist(here, a):
            a, b = b, a
        out.append((a, b))
        here = b
    return out


def _route_wh(inst: Any, v: str, seq: list[str]) -> float:
    if not seq:
        return 0.0
    here, wh = inst.vehicles[v].start, 0.0
    for tid, (a, b) in zip(seq, _walk(inst, v, seq), strict=True):
        wh += inst.move_wh(v, here, a) + inst.task_wh(v, tid)
        here = b
    return wh + inst.move_wh(v, here, inst.vehicles[v].depot)


def _two_opt(inst: Any, v: str, seq: list[str]) -> list[str]:
    best, best_wh = list(seq), _route_wh(inst, v, seq)
    improved = True
    while improved:
        improved = False
        for i in range(len(best) - 1):
            for j in range(i + 1, len(best)):
                cand = best[:i] + best[i : j + 1][::-1] + best[j + 1 :]
                wh = _route_wh(inst, v, cand)
                if wh < best_wh - 1e-9:
                    best, best_wh, improved = cand, wh, True
    return best


def suite(names: tuple[str, ...] | list[str] | None = None) -> dict[str, dict[str, Any]]:
    out = {}
    for key in names or SUITE:
        n, v, s, tight = SUITE[key] if key in SUITE else CALIBRATION[key]
        out[key] = generate(n, v, s, tight=tight, name=key)
    return out


if __name__ == "__main__":
    n, v, s = (int(x) for x in (sys.argv[1:4] + ["20", "3", "1"][len(sys.argv[1:4]) :]))
    json.dump(generate(n, v, s, tight="--tight" in sys.argv), sys.stdout, indent=1)
