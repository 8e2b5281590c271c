"""Long surveys split into parts; the `pierside` command as a script uses it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from shapely.ops import unary_union

from conftest import EXAMPLES, ROOT, load_example
from pierside.core.planner import plan_mission
from pierside.core.split import split_long_surveys
from pierside.models.mission import Mission, SurveyTask

PIERSIDE = ROOT / ".venv" / "bin" / "pierside"


def _cmd() -> list[str]:
    return [str(PIERSIDE)] if PIERSIDE.exists() else [sys.executable, "-m", "pierside.cli"]


def test_split_replaces_long_surveys_by_parts_that_cover_the_area():
    m = Mission.model_validate(load_example("leixoes-phase1.json"))
    m2, parts = split_long_surveys(m, 900)
    assert parts, "some surveys of the example are longer than 15 minutes"
    for orig, ids in parts.items():
        whole = m.task(orig).area.to_shapely()
        pieces = [m2.task(i).area.to_shapely() for i in ids]
        assert len(ids) >= 2
        assert abs(unary_union(pieces).area - whole.area) / whole.area < 0.01
        assert all(isinstance(m2.task(i), SurveyTask) and m2.task(i).payload == m.task(orig).payload for i in ids)
    untouched = [t.id for t in m.tasks if t.id not in parts]
    assert all(m2.task(t) == m.task(t) for t in untouched)


def test_split_lets_several_vehicles_share_one_big_area(oracle):
    doc = load_example("paper-example.json")
    for v in doc["vehicles"]:
        v["payloads"] = ["sidescan", "multibeam", "camera"]
    big = doc["tasks"][1]
    lon, lat = big["area"]["coordinates"][0][0]
    big["area"]["coordinates"] = [[[lon, lat], [lon + 0.008, lat], [lon + 0.008, lat + 0.004],
                                   [lon, lat + 0.004], [lon, lat]]]
    doc["tasks"] = [big]
    whole = plan_mission(Mission.model_validate(doc), engine="auto", time_limit_s=2).plan
    split, parts = split_long_surveys(Mission.model_validate(doc), 1800)
    shared = plan_mission(split, engine="auto", time_limit_s=2).plan
    assert whole.status == shared.status == "solved"
    assert len({s.vehicle for s in shared.steps if s.action == "survey"}) == 2
    assert shared.makespan_s < 0.75 * whole.makespan_s
    assert oracle(split.model_dump(mode="json", exclude_none=True), shared.model_dump(mode="json", by_alias=True)) == []


def test_cli_plan_writes_a_valid_plan_and_a_summary(tmp_path: Path, oracle):
    out = tmp_path / "plan.json"
    r = subprocess.run([*_cmd(), "plan", str(EXAMPLES / "paper-example.json"), "--engine", "lpg",
                        "--time-limit", "5", "-o", str(out), "--pddl", str(tmp_path / "pddl")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    plan = json.loads(out.read_text())
    assert plan["status"] == "solved" and plan["engine"] == "lpg"
    assert oracle(load_example("paper-example.json"), plan) == []
    assert "auv-1" in r.stdout and "auv-2" in r.stdout and "makespan" in r.stdout
    texts = {p.name for p in (tmp_path / "pddl").iterdir()}
    assert {"domain.pddl", "problem.pddl", "plan.pddl"} <= texts
    assert "(:durative-action survey" in (tmp_path / "pddl" / "domain.pddl").read_text()
    chk = subprocess.run([*_cmd(), "check", str(EXAMPLES / "paper-example.json"), str(out)],
                         capture_output=True, text=True, timeout=60)
    assert chk.returncode == 0 and chk.stdout.strip().endswith("valid")


def test_cli_reports_unsolvable_and_bad_missions(tmp_path: Path):
    r = subprocess.run([*_cmd(), "plan", str(EXAMPLES / "paper-example-both-low.json"), "--time-limit", "5"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "sidescan-area" in r.stdout and "diagnosis" in r.stdout
    bad = tmp_path / "bad.json"
    doc = load_example("paper-example.json")
    doc["vehicles"][0]["speed_mps"] = -1
    bad.write_text(json.dumps(doc))
    r = subprocess.run([*_cmd(), "plan", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "vehicles.0.speed_mps" in r.stderr
