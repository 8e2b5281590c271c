"""The OR-Tools routing peer: its plans obey the contract (by the contract's own oracle), it keeps
to the time limit, it never beats the fleet engine's lower bound, and impossible missions are
answered, not raised."""

from __future__ import annotations

import importlib.util
import os
import random
import time
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pierside.core.engines.fleet.bound import lower_bound
from pierside.core.engines.fleet.model import FleetModel
from pierside.core.engines.ortools_peer import OrToolsEngine
from pierside.core.instance import compile_mission
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission

ROOT = Path(__file__).resolve().parents[1]
PAYLOADS = ("sidescan", "multibeam", "edgetech", "camera", "ctd")
LON0, LAT0 = -8.705, 41.175
M_LON, M_LAT = 83_800.0, 111_132.0


def _contract_check() -> Any:
    for d in (os.environ.get("PIERSIDE_CONTRACT_DIR", ""), str(ROOT.parent / "shared" / "contract"),
              str(ROOT / "contract")):
        path = Path(d) / "check_plan.py"
        if d and path.is_file():
            spec = importlib.util.spec_from_file_location("contract_check_plan", path)
            assert spec and spec.loader
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            return mod.check
    return None


ORACLE = _contract_check()


def oracle(mission: dict[str, Any], plan: dict[str, Any]) -> list[str]:
    if ORACLE is None:  # pragma: no cover
        return [] if (plan.get("check") or {}).get("valid", True) else ["product checker failed"]
    errs, _ = ORACLE(mission, plan)
    return errs


def ll(x: float, y: float) -> list[float]:
    return [round(LON0 + x / M_LON, 7), round(LAT0 + y / M_LAT, 7)]


def random_mission(seed: int, n_vehicles: int, n_tasks: int, battery: float = 2000.0) -> dict[str, Any]:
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
    for k in range(n_tasks):
        if sonar and rng.random() < 0.35:
            x, y = rng.uniform(0, 700), rng.uniform(0, 700)
            w, h = rng.uniform(20, 90), rng.uniform(20, 70)
            ring = [ll(x, y), ll(x + w, y), ll(x + w, y + h), ll(x, y + h), ll(x, y)]
            tasks.append({"id": f"area-{k}", "type": "survey", "payload": rng.choice(sonar),
                          "area": {"type": "Polygon", "coordinates": [ring]}})
        else:
            tasks.append({"id": f"contact-{k}", "type": "sample", "payload": rng.choice(carried),
                          "point": ll(rng.uniform(0, 800), rng.uniform(0, 800))})
    return {"name": f"random-{seed}", "vehicles": vehicles, "tasks": tasks}


@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.tuples(st.integers(0, 10**6), st.integers(2, 4), st.integers(3, 15)))
def test_peer_plans_pass_the_oracle_and_respect_the_bound(case: tuple[int, int, int]) -> None:
    mission = random_mission(*case)
    t = time.perf_counter()
    out = plan_mission(Mission.model_validate(mission), engine="ortools", time_limit_s=0.5, diagnose=False)
    assert time.perf_counter() - t < 0.5 + 1.0 + 1.5  # the limit, plus the planner's bound and checks
    doc = out.plan.model_dump(by_alias=True, mode="json")
    assert doc["status"] == "solved", doc["message"]
    assert oracle(mission, doc) == []
    inst = compile_mission(Mission.model_validate(mission))
    assert lower_bound(FleetModel.from_instance(inst), 0.5) <= doc["makespan_s"] + 1e-3  # makespan_s is rounded to ms


def test_peer_respects_time_limit_and_reports_progress() -> None:
    inst = compile_mission(Mission.model_validate(random_mission(8, 3, 15)))
    seen: list[float] = []
    t = time.perf_counter()
    res = OrToolsEngine().solve(inst, 1.0, lambda imp: seen.append(imp.makespan_s))
    assert time.perf_counter() - t < 1.0 + 1.0
    assert res.status == "solved"
    assert res.first_plan_s is not None and seen and seen == sorted(seen, reverse=True)
    ok, why = OrToolsEngine().probe()
    assert ok and "OR-Tools" in why


def test_peer_unsolvable_payload() -> None:
    mission = random_mission(3, 2, 3)
    for v in mission["vehicles"]:
        v["payloads"] = ["ctd"]
    mission["tasks"] = [{"id": "needs-camera", "type": "sample", "payload": "camera", "point": ll(100, 100)}]
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "unsolvable" and res.message and "needs-camera" in res.message


def test_peer_jointly_infeasible_is_an_answer_not_an_exception() -> None:
    mission = {
        "name": "two-far-contacts",
        "vehicles": [{"id": "solo", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 10.0, "move_w": 10.0,
                      "payloads": ["ctd"]}],
        "tasks": [{"id": "east", "type": "sample", "payload": "ctd", "point": ll(1000, 0)},
                  {"id": "west", "type": "sample", "payload": "ctd", "point": ll(-1000, 0)}],
    }
    inst = compile_mission(Mission.model_validate(mission))
    mission["vehicles"][0]["battery_wh"] = round(inst.round_trip("solo", "east")[1] * 1.3, 3)
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status in ("unsolvable", "timeout")
    assert res.message and ("east" in res.message or "west" in res.message or "no solution" in res.message)


def test_peer_no_tasks() -> None:
    mission = random_mission(1, 2, 3)
    mission["tasks"] = []
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "solved" and res.steps == []
