"""Shared fixtures: example missions, the contract's outside checker, random missions."""

from __future__ import annotations

import importlib.util
import json
import random
import sys
from pathlib import Path
from typing import Any

import pytest
from requirements import CONTRACT, PARTS, require

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "domains" / "examples"


def load_example(name: str) -> dict[str, Any]:
    return json.loads((EXAMPLES / name).read_text())


def _oracle_module():
    path = CONTRACT / "check_plan.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("contract_check_plan", path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules.setdefault("contract_check_plan", mod)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


_ORACLE = _oracle_module()


def oracle_check(mission: dict[str, Any], plan: dict[str, Any]) -> list[str]:
    """The contract's own checker (shares no code with the project).

    A test that uses it calls require("checker") first (or takes the `oracle` fixture): a skip here,
    half-way through, would hide the assertions before it behind a "skipped"."""
    if _ORACLE is None:
        raise AssertionError(f"the contract's checker is not at {CONTRACT}: the test must call "
                             "require('checker') as its first line")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        errs, _ = _ORACLE.check(mission, plan)
    return errs


@pytest.fixture
def oracle():
    require("checker")
    return oracle_check


def pytest_terminal_summary(terminalreporter) -> None:
    """One line per missing outside part, before pytest's own list of skips (-ra): what was not tested."""
    parts: dict[str, tuple[int, str]] = {}
    for rep in terminalreporter.stats.get("skipped", []):
        if not isinstance(rep.longrepr, tuple):
            continue
        reason = rep.longrepr[2].removeprefix("Skipped: ")
        part, _, why = reason.partition(": ")
        if part in PARTS:
            n, _ = parts.get(part, (0, why))
            parts[part] = (n + 1, why)
    if parts:
        terminalreporter.section("skipped parts", sep="-", bold=True)
        for part, (n, why) in sorted(parts.items()):
            terminalreporter.write_line(f"{part}: {n} test(s) not run: {why}")
        terminalreporter.write_line("(with CI=true a missing part fails instead)")


PAYLOAD_SETS = [
    ["sidescan", "multibeam", "camera", "ctd"],
    ["edgetech", "camera"],
    ["sidescan", "multibeam", "camera"],
    ["sidescan", "ctd"],
]


def random_mission(n_tasks: int, n_vehicles: int, seed: int, *, battery_wh: float = 700.0,
                   survey_share: float = 0.3, side_m: float = 2000.0) -> dict[str, Any]:
    """A mission like the paper's: a square off Leixões, LAUVs at a pier, areas and contacts."""
    rnd = random.Random(seed)
    lon0, lat0 = -8.7100, 41.1700
    dlat = side_m / 111_320.0
    dlon = side_m / (111_320.0 * 0.7527)
    vehicles = []
    for i in range(n_vehicles):
        vehicles.append({
            "id": f"lauv-{i + 1}", "depot": [lon0 + dlon * 0.5 + 0.0004 * i, lat0 + dlat * 1.02],
            "speed_mps": rnd.choice([1.0, 1.2, 1.5]), "battery_wh": battery_wh, "move_w": 14,
            "payloads": PAYLOAD_SETS[i % len(PAYLOAD_SETS)],
        })
    carried = sorted({p for v in vehicles for p in v["payloads"]})
    sonars = [p for p in carried if p in ("sidescan", "multibeam", "edgetech")] or carried
    points = [p for p in carried if p in ("camera", "ctd")] or carried
    tasks = []
    for j in range(n_tasks):
        x, y = lon0 + rnd.random() * dlon * 0.9, lat0 + rnd.random() * dlat * 0.9
        if rnd.random() < survey_share:
            w, h = rnd.uniform(80, 250) / 111_320 / 0.7527, rnd.uniform(60, 180) / 111_320
            ring = [[x, y], [x + w, y], [x + w, y + h], [x, y + h], [x, y]]
            tasks.append({"id": f"area-{j + 1}", "type": "survey", "payload": rnd.choice(sonars),
                          "area": {"type": "Polygon", "coordinates": [ring]}})
        else:
            tasks.append({"id": f"contact-{j + 1}", "type": "sample", "payload": rnd.choice(points),
                          "point": [x, y]})
    return {"name": f"random-{n_tasks}x{n_vehicles}-{seed}", "vehicles": vehicles, "tasks": tasks}


# -- small random missions for the engines' property tests ------------------------------------
PAYLOADS = ("sidescan", "multibeam", "edgetech", "camera", "ctd")
LON0, LAT0 = -8.705, 41.175
M_LON, M_LAT = 83_800.0, 111_132.0


def ll(x: float, y: float) -> list[float]:
    return [round(LON0 + x / M_LON, 7), round(LAT0 + y / M_LAT, 7)]


def small_mission(seed: int, n_vehicles: int, n_tasks: int, battery: float = 2000.0) -> dict[str, Any]:
    """A random small mission near Leixões, solvable (every payload is carried, big batteries).

    Sometimes two sample contacts share a point, so vehicles have to wait for each other.
    """
    rng = random.Random(seed)
    vehicles = []
    for i in range(n_vehicles):
        v: dict[str, Any] = {
            "id": f"auv-{i}", "depot": ll(900.0, 500.0 - 20.0 * i), "speed_mps": round(rng.uniform(0.8, 2.0), 2),
            "battery_wh": battery, "move_w": float(rng.choice((10, 14, 20))),
            "payloads": sorted(rng.sample(PAYLOADS, rng.randint(1, 3))),
        }
        if rng.random() < 0.3:
            v["position"] = ll(rng.uniform(0, 800), rng.uniform(0, 800))
        vehicles.append(v)
    carried = sorted({p for v in vehicles for p in v["payloads"]})
    sonar = [p for p in carried if p in ("sidescan", "multibeam", "edgetech")]
    tasks: list[dict[str, Any]] = []
    points: list[list[float]] = []
    for k in range(n_tasks):
        if sonar and rng.random() < 0.35:
            x, y = rng.uniform(0, 700), rng.uniform(0, 700)
            w, h = rng.uniform(20, 90), rng.uniform(20, 70)
            ring = [ll(x, y), ll(x + w, y), ll(x + w, y + h), ll(x, y + h), ll(x, y)]
            tasks.append({"id": f"area-{k}", "type": "survey", "payload": rng.choice(sonar),
                          "area": {"type": "Polygon", "coordinates": [ring]}})
        else:
            if points and rng.random() < 0.15:
                pt = rng.choice(points)
            else:
                pt = ll(rng.uniform(0, 800), rng.uniform(0, 800))
                points.append(pt)
            t: dict[str, Any] = {"id": f"contact-{k}", "type": "sample", "payload": rng.choice(carried), "point": pt}
            if rng.random() < 0.3:
                t["duration_s"] = float(rng.choice((20, 90)))
            tasks.append(t)
    return {"name": f"random-{seed}", "vehicles": vehicles, "tasks": tasks}


# -- a Leixões mission mixing phase-1 surveys and phase-2 contacts, for execution tests ------------
def mixed_mission(chart: bool = False) -> dict[str, Any]:
    """Tasks of both Leixões examples; without the examples' chart (keep-out areas, soundings,
    min_depth_m) unless `chart`: the tests that use it read maneuvers and timing, not the chart."""
    p1, p2 = load_example("leixoes-phase1.json"), load_example("leixoes-phase2.json")
    m = json.loads(json.dumps(p1))
    m["name"] = "leixoes-mixed"
    m["tasks"] = p1["tasks"][:3] + p2["tasks"][:5]
    if not chart:
        m.pop("keep_out", None)
        m.pop("depth", None)
        for v in m["vehicles"]:
            v.pop("min_depth_m", None)
    return m


@pytest.fixture(scope="module")
def solved():
    """(plan, mission): the mixed mission planned by the fleet engine."""
    from pierside.core.planner import plan_mission
    from pierside.models.mission import Mission

    mission = Mission.model_validate(mixed_mission())
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-mixed").plan
    assert plan.status == "solved", plan.message
    return plan, mission


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The end-to-end tests run last: Playwright's sync API keeps an event loop running in the main
    thread while its browser lives, and every later `asyncio.run()` would refuse to start."""
    items.sort(key=lambda it: "/e2e/" in str(it.path).replace("\\", "/"))
