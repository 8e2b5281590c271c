"""Plan -> per-vehicle maneuvers (NEPTUS's translation for DUNE), untimed and timed."""

from __future__ import annotations

import pytest

from pierside.core import dune_timing
from pierside.core.geo import LocalFrame, distance_m, path_length_m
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
        mans = mv.vehicle_maneuvers(plan, mission, v.id)
        for k, m in enumerate(mans):
            s = plan.steps[m.step]
            kinds.add((s.action, m.kind, m.role))
            if s.action == "move" and m.role == "step":
                assert (m.z, m.z_units) == (3.0, "DEPTH")
                if k > 0 and isinstance(mans[k - 1], mv.Loiter):
                    # out of a loiter: a FollowPath from the sample's point (DUNE goes back to it)
                    assert isinstance(m, mv.FollowPath) and m.points[0] == tuple(s.path[0])
                    assert m.points[-1] == tuple(s.path[-1])
                    assert m.speed_mps == v.speed_mps  # the way back to the point makes it no faster
                else:
                    assert isinstance(m, mv.Goto)
                    assert m.speed_mps == v.speed_mps
                    assert distance_m(m.lonlat, s.path[-1]) < 0.01
            elif s.action == "survey":
                assert isinstance(m, mv.FollowPath)
                spec = catalogue[tasks[s.task].payload]
                assert (m.z, m.z_units) == (spec.altitude_m, "ALTITUDE")
                assert m.points == [tuple(p) for p in s.path]  # exactly the checked coverage path
                assert m.start_settings[0].params == {"Active": "true"}
                assert m.end_settings[0].params == {"Active": "false"}
                assert m.start_settings[0].entity == mv.payload_entity(spec_name := tasks[s.task].payload, v)
                assert spec_name in ("sidescan", "multibeam", "edgetech")
                assert m.expected_s == pytest.approx(s.duration_s)
            elif s.action == "sample":
                assert isinstance(m, mv.Loiter)
                t = tasks[s.task]
                assert isinstance(t, SampleTask)
                assert distance_m(m.lonlat, t.point) < 0.01
                # the step is the run out to the circle plus the task's time on it (DUNE counts from
                # there); after a PopUp the vehicle comes back from where that left it, further
                after_popup = k > 0 and isinstance(mans[k - 1], mv.PopUp)
                assert s.loiter_join_s == pytest.approx(dune_timing.loiter_join_s(v.speed_mps)
                                                        + (dune_timing.AFTER_POPUP_S if after_popup else 0.0))
                assert m.duration_s == pytest.approx(s.duration_s - s.loiter_join_s)
                assert m.duration_s == pytest.approx(t.duration_s or mission.settings.sample_s)
                assert m.expected_s == pytest.approx(s.duration_s)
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


def test_popups_are_planned_after_long_transits_only(solved):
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
            long_ = path_length_m(s.path) > dune_timing.POPUP_AFTER_M
            want = long_ and nxt is not None and nxt.action != "communicate"
            assert len(popups) == (1 if want else 0), (v.id, i, path_length_m(s.path), nxt and nxt.action)
            # the plan carries the PopUp's time: the move lasts its transit plus the PopUp
            assert s.popup_s == (dune_timing.POPUP_S if want else 0.0)
            # ... and its transit as DUNE flies it (bends, a start on a loiter circle or after a
            # PopUp), never less than the path at the vehicle's speed
            transit = path_length_m(s.path) / v.speed_mps
            prev = steps[k - 1][1] if k > 0 else None
            frame = LocalFrame(*s.path[0])
            dune = dune_timing.move_time(frame.to_xy_array(s.path).tolist(), v.speed_mps,
                                         from_loiter=prev is not None and prev.action == "sample",
                                         after_popup=prev is not None and bool(prev.popup_s))
            assert s.duration_s == pytest.approx(max(transit, dune.at(v.speed_mps)) + s.popup_s, rel=1e-3)
            if prev is not None and prev.action == "sample":  # DUNE goes back to the point first
                assert s.duration_s > transit + s.popup_s + 5.0
            assert s.energy_wh == pytest.approx(v.move_w * s.duration_s / 3600.0)
            goto = next(m for m in mans if m.step == i and m.role == "step")
            assert goto.expected_s == pytest.approx(s.duration_s - s.popup_s)
            if popups:
                # the PopUp comes right after its move, at the move's end
                j = next(idx for idx, m in enumerate(mans) if m is popups[0])
                assert mans[j - 1].step == i and mans[j - 1].role == "step"
                assert distance_m(popups[0].lonlat, s.path[-1]) < 0.01
                assert popups[0].expected_s == dune_timing.POPUP_S
                assert popups[0].current_position and popups[0].wait_at_surface
                n_popups += 1
    assert n_popups > 0
    assert plan.check is not None and plan.check.valid, plan.check


def test_plans_without_popup_s_get_the_rule():
    # a plan made before popup_s existed (hand-made here): the export applies the rule itself
    plan, mission = _hand_plan(60.0)
    assert all(s.popup_s is None for s in plan.steps)
    assert [m.kind for m in mv.vehicle_maneuvers(plan, mission, "v1")][:2] == ["Goto", "PopUp"]
    assert "PopUp" not in [m.kind for m in mv.vehicle_maneuvers(plan, mission, "v1", popup_after_m=1e9)]
    # a planned popup_s of 0 means none, whatever the length
    steps = [s.model_copy(update={"popup_s": 0.0}) if s.action == "move" else s for s in plan.steps]
    plan0 = plan.model_copy(update={"steps": steps})
    assert "PopUp" not in [m.kind for m in mv.vehicle_maneuvers(plan0, mission, "v1")]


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


def test_timed_variant_holds_then_moves_at_the_planned_pace(solved):
    plan, mission = solved
    pad = 60.0
    sched = mv.padded_schedule(plan, pad)
    for v in mission.vehicles:
        mans = mv.vehicle_maneuvers(plan, mission, v.id, timed=True, padding_s=pad)
        steps = mv.vehicle_steps(plan, v.id)
        for k, (i, s) in enumerate(steps):
            mine = [m for m in mans if m.step == i]
            waits = [m for m in mine if m.role == "wait"]
            if s.action == "move":
                # DUNE's ScheduledGoto has no speed (it speeds up to its maximum when late): the
                # transit is a Goto at the vehicle's planned speed, after a hold until its departure
                goto = next(m for m in mine if m.role == "step")
                assert isinstance(goto, mv.Goto) and goto.speed_mps == v.speed_mps
                assert distance_m(goto.lonlat, s.path[-1]) < 0.01
                assert len(waits) == (1 if sched[i] > 1e-6 else 0)
            else:
                reached = k > 0 and steps[k - 1][1].action in ("move", "survey")
                # an action reached by a move starts when the vehicle is there; others wait for their start
                assert len(waits) == (0 if reached else 1)
            for w in waits:
                assert isinstance(w, mv.ScheduledGoto) and w.arrival_s == pytest.approx(sched[i])
                assert mine.index(w) == 0  # the hold comes first
                assert distance_m(w.lonlat, plan.locations[s.from_]) < 0.01  # where the vehicle already is
            for m in mine:
                assert m.planned_start_s == pytest.approx(sched[i])
        assert not any(isinstance(m, mv.ScheduledGoto) and m.role == "step" for m in mans)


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
    assert all(s.loiter_join_s is None for s in plan.steps)  # hand-made: no run-out planned
    assert sum(m.duration_s for m in loiters) == pytest.approx(80_000.0)
    # the payload goes on once at the start and off once at the end
    assert loiters[0].start_settings and not loiters[0].end_settings
    assert loiters[1].end_settings and not loiters[1].start_settings
    assert [m.kind for m in mans] == ["Goto", "PopUp", "Loiter", "Loiter", "FollowPath", "StationKeeping"]


def test_unknown_vehicle():
    plan, mission = _hand_plan(60.0)
    with pytest.raises(KeyError):
        mv.vehicle_maneuvers(plan, mission, "nobody")


def _small_mission(**vehicle: object) -> Mission:
    box = [[-8.7060, 41.1810], [-8.7050, 41.1810], [-8.7050, 41.1805], [-8.7060, 41.1805], [-8.7060, 41.1810]]
    return Mission.model_validate({
        "name": "small", "vehicles": [{"id": "v1", "depot": [-8.7034, 41.1820], "speed_mps": 1.0,
                                       "battery_wh": 700, "payloads": ["sidescan", "camera", "ctd"], **vehicle}],
        "tasks": [{"id": "area-1", "type": "survey", "payload": "sidescan",
                   "area": {"type": "Polygon", "coordinates": [box]}},
                  {"id": "cam-1", "type": "sample", "payload": "camera", "point": [-8.7070, 41.1800]},
                  {"id": "ctd-1", "type": "sample", "payload": "ctd", "point": [-8.7062, 41.1800]}]})


def _plan_of(mission: Mission) -> PlanDocument:
    from pierside.core.planner import plan_mission

    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-small").plan
    assert plan.status == "solved", plan.message
    return plan


def test_no_altimeter_works_at_a_depth_and_the_plan_says_why():
    with_alt = _small_mission()
    without = _small_mission(altimeter=False)
    assert with_alt.vehicles[0].altimeter is True  # the default: as before
    plan = _plan_of(without)
    mans = mv.vehicle_maneuvers(plan, without, "v1")
    assert {m.z_units for m in mans} == {"DEPTH"}
    work = [m for m in mans if m.action in ("survey", "sample") and m.payload in ("sidescan", "camera")]
    assert work and all(m.z == 3.0 for m in work)
    assert "v1 has no altimeter: its sidescan survey of area-1 runs at 3 m depth instead of 5 m altitude" in plan.notes
    assert "v1 has no altimeter: its camera sample of cam-1 runs at 3 m depth instead of 2 m altitude" in plan.notes
    assert not any("ctd-1" in n for n in plan.notes)  # the CTD works at a depth anyway
    # with an altimeter: the payload altitudes, and the note about shallow water instead
    plan_a = _plan_of(with_alt)
    units = {(m.payload, m.z_units, m.z) for m in mv.vehicle_maneuvers(plan_a, with_alt, "v1") if m.payload}
    assert units == {("sidescan", "ALTITUDE", 5.0), ("camera", "ALTITUDE", 2.0), ("ctd", "DEPTH", 3.0)}
    assert not any("no altimeter" in n for n in plan_a.notes)
    assert any("water column not deep enough" in n for n in plan_a.notes)


def test_entity_labels_default_overridden_or_none():
    mission = _small_mission(entities={"sidescan": "SSS-872", "camera": None})
    plan = _plan_of(mission)
    by_payload = {m.payload: m for m in mv.vehicle_maneuvers(plan, mission, "v1") if m.payload}
    assert [st.entity for st in by_payload["sidescan"].start_settings] == ["SSS-872"]
    assert by_payload["camera"].start_settings == [] and by_payload["camera"].end_settings == []
    assert [st.entity for st in by_payload["ctd"].end_settings] == ["CTD"]  # the default table
    assert mv.payload_entity("edgetech") == "Sidescan"  # the Edgetech 2205's label on a LAUV
    with pytest.raises(ValueError, match="entities"):
        _small_mission(entities={"sidescan": ""})


def test_with_soundings_no_step_asks_for_more_water_than_there_is():
    """The Leixões examples carry the APDL soundings: an altitude held only where the water is
    deeper than it (plus the margin), a depth never within a metre of the shallowest bottom."""
    from conftest import mixed_mission
    from pierside.core import working_z as wz
    from pierside.core.planner import plan_mission

    mission = Mission.model_validate(mixed_mission(chart=True))
    plan = plan_mission(mission, engine="fleet", time_limit_s=5.0, mission_id="m-chart").plan
    assert plan.status == "solved", plan.message
    chart = wz.mission_chart(mission)
    assert chart is not None
    shallow_work = 0
    for v in mission.vehicles:
        for m in mv.vehicle_maneuvers(plan, mission, v.id):
            s = plan.steps[m.step]
            where = s.path if s.action in ("move", "survey") else [m.lonlat]
            water = wz.least_water(chart, where)
            if water is None or s.action == "communicate" or m.role != "step":
                continue
            if m.z_units == "ALTITUDE":
                assert water >= m.z + wz.ALTITUDE_MARGIN_M, (s.action, s.task, water, m.z)
            else:
                assert m.z <= max(wz.MIN_WORK_DEPTH_M, water - wz.BOTTOM_CLEARANCE_M) + 1e-9, (s.action, water, m.z)
            if s.action == "survey" and m.z_units == "DEPTH":
                shallow_work += 1
                assert any(n.startswith(f"{s.task}: the water under {v.id}") for n in plan.notes), plan.notes
    assert shallow_work > 0  # the harbour's own areas are shallower than a sidescan's 5 m altitude
