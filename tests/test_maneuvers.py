"""Plan -> per-vehicle maneuvers (NEPTUS's translation for DUNE), untimed and timed."""

from __future__ import annotations

import pytest

from pierside.core.geo import distance_m, path_length_m
from pierside.execution import maneuvers as mv
from pierside.models.mission import Mission, SampleTask
from pierside.models.plan import PlanDocument, PlanStep


def test_every_step_becomes_maneuvers_in_order(solved):
    plan, mission = solved
    all_mans = mv.build_maneuvers(plan, mission)
    assert set(all_mans) == {v.id for v in mission.vehicles}
    for v in mission.vehicles:
        steps = mv.vehicle_steps(plan, v.id)
        mans = all_mans[v.id]
        # the steps' order is kept, and every step has its own maneuvers
        seen = list(dict.fromkeys(m.step for m in mans))
        assert seen == [i for i, _ in steps]
        for m in mans:
            s = plan.steps[m.step]
            assert m.vehicle == v.id == s.vehicle
            assert m.action == s.action and m.task == s.task
            assert m.planned_start_s == pytest.approx(s.start_s)
            assert m.planned_duration_s == pytest.approx(s.duration_s)
        ids = [m.man_id for m in mans]
        assert len(ids) == len(set(ids))


def test_translation_per_action(solved):
    plan, mission = solved
    catalogue = mission.catalogue()
    tasks = {t.id: t for t in mission.tasks}
    kinds = set()
    for v in mission.vehicles:
        for m in mv.vehicle_maneuvers(plan, mission, v.id):
            s = plan.steps[m.step]
            kinds.add((s.action, m.kind, m.role))
            if s.action == "move" and m.role == "step":
                assert isinstance(m, mv.Goto)
                assert (m.z, m.z_units) == (3.0, "DEPTH")
                assert m.speed_mps == v.speed_mps
                assert distance_m(m.lonlat, s.path[-1]) < 0.01
            elif s.action == "survey":
                assert isinstance(m, mv.FollowPath)
                spec = catalogue[tasks[s.task].payload]
                assert (m.z, m.z_units) == (spec.altitude_m, "ALTITUDE")
                assert m.points == [tuple(p) for p in s.path]  # exactly the checked coverage path
                assert m.start_settings[0].params == {"Active": "true"}
                assert m.end_settings[0].params == {"Active": "false"}
                assert m.start_settings[0].entity == mv.payload_entity(spec_name := tasks[s.task].payload)
                assert spec_name in ("sidescan", "multibeam", "edgetech")
            elif s.action == "sample":
                assert isinstance(m, mv.Loiter)
                t = tasks[s.task]
                assert isinstance(t, SampleTask)
                assert distance_m(m.lonlat, t.point) < 0.01
                assert m.duration_s == pytest.approx(s.duration_s)
                if t.payload == "camera":
                    assert (m.z, m.z_units) == (2.0, "ALTITUDE")
                else:  # the CTD has no altitude: it works at the transit depth
                    assert (m.z, m.z_units) == (3.0, "DEPTH")
                assert m.start_settings and m.end_settings
            elif s.action == "communicate":
                assert isinstance(m, mv.StationKeeping)
                assert (m.z, m.z_units) == (0.0, "DEPTH")
                assert distance_m(m.lonlat, v.depot) < 0.01
                assert m.duration_s == pytest.approx(s.duration_s)
    assert {k[0] for k in kinds} == {"move", "survey", "sample", "communicate"}


def test_popup_after_long_transits_only(solved):
    plan, mission = solved
    n_popups = 0
    for v in mission.vehicles:
        steps = mv.vehicle_steps(plan, v.id)
        mans = mv.vehicle_maneuvers(plan, mission, v.id)
        for k, (i, s) in enumerate(steps):
            if s.action != "move":
                continue
            popups = [m for m in mans if m.step == i and isinstance(m, mv.PopUp)]
            nxt = steps[k + 1][1] if k + 1 < len(steps) else None
            long_ = path_length_m(s.path) > mv.POPUP_AFTER_M
            want = long_ and nxt is not None and nxt.action != "communicate"
            assert len(popups) == (1 if want else 0), (v.id, i, path_length_m(s.path), nxt and nxt.action)
            if popups:
                # the PopUp comes right after its move, at the move's end
                j = next(idx for idx, m in enumerate(mans) if m is popups[0])
                assert mans[j - 1].step == i and mans[j - 1].role == "step"
                assert distance_m(popups[0].lonlat, s.path[-1]) < 0.01
                n_popups += 1
    assert n_popups > 0
    # a threshold above every transit removes them
    mans = mv.build_maneuvers(plan, mission, popup_after_m=1e9)
    assert not any(isinstance(m, mv.PopUp) for ms in mans.values() for m in ms)


def test_padded_schedule(solved):
    plan, _ = solved
    assert mv.padded_schedule(plan, 0.0) == {i: s.start_s for i, s in enumerate(plan.steps)}
    pad = 90.0
    sched = mv.padded_schedule(plan, pad)
    for v in {s.vehicle for s in plan.steps}:
        steps = mv.vehicle_steps(plan, v)
        for (i, s), (j, _) in zip(steps, steps[1:], strict=False):
            # every step keeps its order and gets at least `pad` of slack before the next
            assert sched[j] >= sched[i] + s.duration_s + pad - 1e-6
        for i, _ in steps:
            assert sched[i] >= plan.steps[i].start_s - 1e-9
    # at most the padding per step of the longest vehicle sequence, plus the plan's own waits
    longest = max(len(mv.vehicle_steps(plan, v)) for v in {s.vehicle for s in plan.steps})
    padded_end = max(sched[i] + s.duration_s for i, s in enumerate(plan.steps))
    assert padded_end <= plan.makespan_s + pad * longest + 1e-6


def test_timed_variant_schedules_arrivals(solved):
    plan, mission = solved
    pad = 60.0
    sched = mv.padded_schedule(plan, pad)
    for v in mission.vehicles:
        mans = mv.vehicle_maneuvers(plan, mission, v.id, timed=True, padding_s=pad)
        steps = mv.vehicle_steps(plan, v.id)
        for k, (i, s) in enumerate(steps):
            mine = [m for m in mans if m.step == i]
            if s.action == "move":
                goto = next(m for m in mine if m.role == "step")
                assert isinstance(goto, mv.ScheduledGoto)
                assert goto.arrival_s == pytest.approx(sched[i] + s.duration_s)
                assert distance_m(goto.lonlat, s.path[-1]) < 0.01
            else:
                waits = [m for m in mine if m.role == "wait"]
                reached = k > 0 and steps[k - 1][1].action in ("move", "survey")
                # an action reached by a move starts when the vehicle is there; others wait for their start
                assert len(waits) == (0 if reached else 1)
                for w in waits:
                    assert isinstance(w, mv.ScheduledGoto) and w.arrival_s == pytest.approx(sched[i])
            for m in mine:
                assert m.planned_start_s == pytest.approx(sched[i])


def _hand_plan(duration_s: float) -> tuple[PlanDocument, Mission]:
    depot, point = (-8.7040, 41.1860), (-8.7000, 41.1840)
    mission = Mission.model_validate({
        "name": "long-ctd", "vehicles": [{"id": "v1", "depot": list(depot), "speed_mps": 1.0, "battery_wh": 700,
                                          "payloads": ["ctd"]}],
        "tasks": [{"id": "c1", "type": "sample", "payload": "ctd", "point": list(point), "duration_s": duration_s}]})
    d = distance_m(depot, point)
    locs = {"v1-depot": depot, "c1-point": point}

    def step(action, frm, to, start, dur, task=None, path=None):
        return PlanStep(vehicle="v1", action=action, task=task, **{"from": frm}, to=to, start_s=start,
                        duration_s=dur, energy_wh=0.0, path=path)

    steps = [step("move", "v1-depot", "c1-point", 0, d, path=[depot, point]),
             step("sample", "c1-point", "c1-point", d, duration_s, task="c1"),
             step("move", "c1-point", "v1-depot", d + duration_s, d, path=[point, depot]),
             step("communicate", "v1-depot", "v1-depot", 2 * d + duration_s, 60, task="c1")]
    plan = PlanDocument(id="p-hand", mission_id="m-hand", status="solved", engine="hand",
                        makespan_s=2 * d + duration_s + 60, solve_time_s=0, locations=locs, steps=steps)
    return plan, mission


def test_long_holds_are_split_for_imc():
    plan, mission = _hand_plan(80_000.0)
    mans = mv.vehicle_maneuvers(plan, mission, "v1")
    loiters = [m for m in mans if isinstance(m, mv.Loiter)]
    assert len(loiters) == 2
    assert all(m.duration_s <= mv.IMC_MAX_DURATION_S for m in loiters)
    assert sum(m.duration_s for m in loiters) == pytest.approx(80_000.0)
    # the payload goes on once at the start and off once at the end
    assert loiters[0].start_settings and not loiters[0].end_settings
    assert loiters[1].end_settings and not loiters[1].start_settings
    assert [m.kind for m in mans] == ["Goto", "PopUp", "Loiter", "Loiter", "Goto", "StationKeeping"]


def test_unknown_vehicle():
    plan, mission = _hand_plan(60.0)
    with pytest.raises(KeyError):
        mv.vehicle_maneuvers(plan, mission, "nobody")
