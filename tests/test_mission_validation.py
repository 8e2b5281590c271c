"""Bad missions are refused with the field named; good ones keep their meaning."""

from __future__ import annotations

import copy
import json

import pytest
from pydantic import ValidationError

from conftest import load_example
from pierside.models.mission import Mission

BASE = load_example("paper-example.json")


def errors_of(doc) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as exc:
        Mission.model_validate(doc)
    return [(".".join(str(x) for x in e["loc"]), e["msg"]) for e in exc.value.errors()]


def mutated(fn):
    doc = copy.deepcopy(BASE)
    fn(doc)
    return doc


def test_example_is_valid_and_defaults_apply():
    m = Mission.model_validate(BASE)
    assert m.settings.communicate_s == 60 and m.settings.sample_s == 60
    assert m.vehicles[0].start == tuple(BASE["vehicles"][0]["depot"])
    assert m.catalogue()["camera"].power_w == 50


@pytest.mark.parametrize(
    "fn, where, words",
    [
        (lambda d: d["tasks"][0].update(payload="lidar"), "tasks", "lidar"),
        (lambda d: d["vehicles"][0]["payloads"].append("sonar-x"), "vehicles", "sonar-x"),
        (lambda d: d["vehicles"][0].update(speed_mps=-1), "vehicles.0.speed_mps", "greater than 0"),
        (lambda d: d["vehicles"][0].update(speed_mps=0), "vehicles.0.speed_mps", "greater than 0"),
        (lambda d: d["vehicles"][1].update(id="auv-1"), "vehicles", "duplicate"),
        (lambda d: d["tasks"][1].update(id="multibeam-area"), "tasks", "duplicate"),
        (lambda d: d["tasks"][1].update(id="AUV-1"), "tasks", "duplicate"),
        (lambda d: d["tasks"][2].update(point=[-200, 41]), "tasks.2.sample.point", "longitude"),
        (lambda d: d["tasks"][2].update(point=[-8.7, 95]), "tasks.2.sample.point", "latitude"),
        (lambda d: d["vehicles"][0].update(battery_wh=float("nan")), "vehicles.0.battery_wh", "finite"),
        (lambda d: d["vehicles"][0].update(depot=[1, 2, 3]), "vehicles.0.depot", "[lon, lat]"),
        (lambda d: d["tasks"][0]["area"]["coordinates"][0].pop(), "tasks.0.survey.area", "closed"),
        (lambda d: d.update(vehicles=[]), "vehicles", "at least 1"),
        (lambda d: d["tasks"][2].update(duration_s=-5), "tasks.2.sample.duration_s", "greater than 0"),
        (lambda d: d["tasks"][0].update(type="dive"), "tasks.0", "tag"),
        (lambda d: d.update(payloads={"sidescan": {"power_w": -1, "swath_m": 30}}), "payloads.sidescan.power_w",
         "greater than or equal"),
    ],
)
def test_bad_input_names_the_field(fn, where, words):
    errs = errors_of(mutated(fn))
    assert any(loc.startswith(where) and words.lower() in msg.lower() for loc, msg in errs), errs


def test_self_intersecting_polygon_is_refused():
    bow_tie = [[-8.705, 41.183], [-8.703, 41.184], [-8.703, 41.183], [-8.705, 41.184], [-8.705, 41.183]]
    errs = errors_of(mutated(lambda d: d["tasks"][0]["area"].update(coordinates=[bow_tie])))
    assert any("tasks.0" in loc and "Self-intersection" in msg for loc, msg in errs), errs


def test_degenerate_polygon_is_refused():
    line = [[-8.705, 41.183], [-8.704, 41.183], [-8.703, 41.183], [-8.705, 41.183]]
    errs = errors_of(mutated(lambda d: d["tasks"][0]["area"].update(coordinates=[line])))
    assert any("tasks.0" in loc for loc, _ in errs)


def test_custom_payload_extends_the_catalogue():
    doc = mutated(lambda d: (d.update(payloads={"magnetometer": {"power_w": 2, "swath_m": 10}}),
                             d["vehicles"][0]["payloads"].append("magnetometer"),
                             d["tasks"][0].update(payload="magnetometer")))
    m = Mission.model_validate(doc)
    assert m.catalogue()["magnetometer"].swath_m == 10
    assert m.catalogue()["sidescan"].swath_m == 30


def test_round_trip_through_json_is_lossless():
    m = Mission.model_validate(BASE)
    again = Mission.model_validate_json(json.dumps(m.model_dump(mode="json", exclude_none=True)))
    assert again == m
