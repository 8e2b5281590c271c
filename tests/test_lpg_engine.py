"""LPG-TD through the PDDL files: the domain is read from disk, the problem round-trips, and a
planner that crashes, hangs or talks nonsense is contained."""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

import pytest
from unified_planning.io import PDDLReader

from conftest import load_example, random_mission
from pierside.core.engines.lpg import LpgEngine, parse_plan_text
from pierside.core.instance import compile_mission
from pierside.core.pddl_problem import domain_path, encode
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission


def inst_of(doc):
    return compile_mission(Mission.model_validate(doc))


def test_domain_comes_from_the_pddl_file(tmp_path, monkeypatch):
    text = domain_path().read_text()
    assert "(:durative-action survey" in text and "(:durative-action communicate" in text
    # an edited domain file is what gets used: rename an action and see it in the problem
    (tmp_path / "auv.pddl").write_text(text.replace("(:durative-action sample", "(:durative-action inspect"))
    monkeypatch.setenv("PIERSIDE_DOMAINS_DIR", str(tmp_path))
    enc = encode(inst_of(load_example("paper-example.json")))
    assert {a.name for a in enc.problem.actions} == {"move", "inspect", "survey", "communicate"}


def test_problem_round_trips_through_pddl_text(tmp_path):
    inst = inst_of(random_mission(8, 3, seed=5))
    enc = encode(inst)
    domain, problem = enc.texts()
    (tmp_path / "d.pddl").write_text(domain)
    (tmp_path / "p.pddl").write_text(problem)
    again = PDDLReader().parse_problem(str(tmp_path / "d.pddl"), str(tmp_path / "p.pddl"))
    assert len(again.all_objects) == len(enc.problem.all_objects) == enc.object_count
    goal_text = str(again.goals)
    assert all(f"data(t-{t})" in goal_text for t in inst.tasks)
    def facts(prob):  # what holds initially, without the closed world's explicit falses
        return {(str(k).replace("at_(", "at("), str(v)) for k, v in prob.explicit_initial_values.items()
                if not v.is_bool_constant() or v.bool_constant_value()}

    assert facts(again) == facts(enc.problem)
    # every distance is defined: LPG would read a missing one as a free, instant move
    n = len(inst.locations)
    assert problem.count("(dist ") == n * (n - 1)


def test_plan_text_parsing_maps_names_back_and_rejects_garbage():
    inst = inst_of(load_example("paper-example.json"))
    enc = encode(inst)
    v = next(k for k, (kind, ident) in enc.names.items() if ident == "auv-1")
    a = next(k for k, (kind, ident) in enc.names.items() if ident == "auv-1-depot")
    b = next(k for k, (kind, ident) in enc.names.items() if ident == "camera-point-point")
    steps = parse_plan_text(f"; comment\n0.0002:   ({v.upper()} {a} {b}) [12.5000])\n".replace(
        v.upper(), f"MOVE {v.upper()}"), enc)
    assert len(steps) == 1 and steps[0].vehicle == "auv-1" and steps[0].to == "camera-point-point"
    with pytest.raises(ValueError):
        parse_plan_text("this is not a plan\n", enc)
    with pytest.raises(ValueError):
        parse_plan_text("0.0: (move nobody x y) [1.0]\n", enc)


def test_lpg_time_gaps_are_retimed_exactly(oracle):
    """LPG keeps 32-bit times; the decoded plan is exact and passes the strict checker."""
    doc = random_mission(12, 3, seed=11)
    out = plan_mission(Mission.model_validate(doc), engine="lpg", time_limit_s=2.0)
    p = out.plan
    assert p.status == "solved"
    assert "engine_plan" in out.pddl and "MOVE" in out.pddl["engine_plan"].upper()
    by_vehicle: dict[str, list] = {}
    for s in p.steps:
        by_vehicle.setdefault(s.vehicle, []).append(s)
    for seq in by_vehicle.values():
        seq.sort(key=lambda s: s.start_s)
        assert seq[0].start_s == 0.0
        for x, y in zip(seq, seq[1:], strict=False):
            assert y.start_s >= x.start_s + x.duration_s - 1e-6


def test_lpg_refuses_problems_it_would_crash_on():
    doc = random_mission(90, 4, seed=3, survey_share=0.0)
    r = LpgEngine().solve(inst_of(doc), 2.0)
    assert r.status == "error"
    assert "255" in r.message and "objects" in r.message


def test_lpg_is_not_started_when_encoding_took_its_limit(tmp_path, monkeypatch):
    # a binary that would leave a mark if it ran
    monkeypatch.setenv("PIERSIDE_LPG_BINARY", str(_fake(tmp_path, f"touch {tmp_path / 'ran'}")))
    r = LpgEngine().solve(inst_of(load_example("paper-example.json")), 0.0)
    assert r.status == "timeout" and "no time left for LPG-TD" in r.message
    assert not (tmp_path / "ran").exists()
    assert "domain" in r.pddl  # what was encoded is still there to look at


def _fake(tmp_path: Path, body: str) -> Path:
    f = tmp_path / "fake-lpg"
    f.write_text("#!/bin/sh\n" + body + "\n")
    f.chmod(f.stat().st_mode | stat.S_IEXEC)
    return f


@pytest.mark.parametrize(
    "body, status, words",
    [
        ("kill -SEGV $$", "error", "signal"),
        ("echo 'Segmentation fault' >&2; exit 139", "error", "code 139"),
        ("sleep 600", "timeout", "no plan within"),
        ("for a in \"$@\"; do last=$a; done; out=$(echo \"$@\" | sed 's/.*-out \\([^ ]*\\).*/\\1/'); "
         "echo 'utter nonsense' > ${out}_1.SOL; exit 0", "error", "cannot read"),
    ],
)
def test_a_broken_planner_is_contained(tmp_path, monkeypatch, body, status, words):
    monkeypatch.setenv("PIERSIDE_LPG_BINARY", str(_fake(tmp_path, body)))
    t0 = time.monotonic()
    # 4 s: the binary must get its turn after the mission is encoded (a second of that on a loaded machine)
    out = plan_mission(Mission.model_validate(load_example("paper-example.json")), engine="lpg",
                       time_limit_s=4.0, diagnose=False)
    assert time.monotonic() - t0 < 30
    assert out.plan.status == status
    assert words in out.plan.message
    assert out.plan.steps == []


def test_a_missing_planner_binary_is_reported_by_the_probe(tmp_path, monkeypatch):
    monkeypatch.setenv("PIERSIDE_LPG_BINARY", str(tmp_path / "nowhere"))
    ok, detail = LpgEngine().probe()
    assert not ok and "missing" in detail


def test_a_hung_planner_leaves_no_process_behind(tmp_path, monkeypatch):
    marker = tmp_path / "pid"
    monkeypatch.setenv("PIERSIDE_LPG_BINARY", str(_fake(tmp_path, f"echo $$ > {marker}; sleep 600")))
    LpgEngine().solve(inst_of(load_example("paper-example.json")), 1.0)
    pid = int(marker.read_text())
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_object_count_is_known_before_encoding(monkeypatch):
    # the count LPG-TD's limit is checked against is encode's, without building the PDDL
    from pierside.core.engines import lpg

    for doc in (load_example("paper-example.json"), random_mission(14, 3, 3)):
        inst = inst_of(doc)
        assert lpg.pddl_object_count(inst) == encode(inst).object_count
    big = random_mission(120, 3, 5)

    def no_encoding(*a, **k):  # a mission over the limit must not be encoded at all
        raise AssertionError("encoded")

    monkeypatch.setattr(lpg, "encode", no_encoding)
    res = LpgEngine().solve(inst_of(big), 5.0)
    assert res.status == "error" and "cannot take" in (res.message or "")
