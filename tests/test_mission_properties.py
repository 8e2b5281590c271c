"""Properties of mission validation (hypothesis): any valid mission round-trips through its JSON
form unchanged, and no input whatever makes validation raise anything but ValidationError."""

from __future__ import annotations

import contextlib
import copy
import json
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from conftest import load_example
from pierside.models.catalogue import BUILTIN_PAYLOADS
from pierside.models.mission import Mission

PAYLOADS = sorted(BUILTIN_PAYLOADS)
SETTINGS = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
ident = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,20}", fullmatch=True)
lon = st.floats(-179.0, 179.0, allow_nan=False)
lat = st.floats(-84.0, 84.0, allow_nan=False)


@st.composite
def polygons(draw) -> dict:
    """A convex quadrilateral (a rotated rectangle) of 20 m to 1 km a side, closed."""
    x0, y0 = draw(st.floats(-170, 170)), draw(st.floats(-80, 80))
    w, h = draw(st.floats(2e-4, 1e-2)), draw(st.floats(2e-4, 1e-2))
    a = draw(st.floats(0, math.pi))
    c, s = math.cos(a), math.sin(a)
    pts = [(x0 + dx * c - dy * s, y0 + dx * s + dy * c) for dx, dy in ((0, 0), (w, 0), (w, h), (0, h))]
    ring = [[round(p[0], 7), round(p[1], 7)] for p in pts]
    return {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}


@st.composite
def missions(draw) -> dict:
    n_v = draw(st.integers(1, 4))
    ids = draw(st.lists(ident, min_size=n_v + 6, max_size=n_v + 6, unique_by=str.lower))
    vehicles = []
    for i in range(n_v):
        v = {"id": ids[i], "depot": [draw(lon), draw(lat)],
             "speed_mps": draw(st.floats(0.05, 10.0)), "battery_wh": draw(st.floats(0, 1_000_000)),
             "payloads": draw(st.lists(st.sampled_from(PAYLOADS), unique=True, max_size=5))}
        if draw(st.booleans()):
            v["position"] = [draw(lon), draw(lat)]
        if draw(st.booleans()):
            v["move_w"] = draw(st.floats(0, 1000))
        if draw(st.booleans()):
            v["available"] = draw(st.booleans())
        vehicles.append(v)
    tasks = []
    for tid in ids[n_v:n_v + draw(st.integers(0, 6))]:
        if draw(st.booleans()):
            tasks.append({"id": tid, "type": "survey", "payload": draw(st.sampled_from(PAYLOADS)),
                          "area": draw(polygons())})
        else:
            t = {"id": tid, "type": "sample", "payload": draw(st.sampled_from(PAYLOADS)), "point": [draw(lon), draw(lat)]}
            if draw(st.booleans()):
                t["duration_s"] = draw(st.floats(1, 86_400))
            tasks.append(t)
    doc = {"name": draw(st.text(min_size=1, max_size=40)), "vehicles": vehicles, "tasks": tasks}
    if draw(st.booleans()):
        doc["settings"] = {"communicate_s": draw(st.floats(1, 3600)), "sample_s": draw(st.floats(1, 3600))}
    if draw(st.booleans()):
        doc["payloads"] = {"laser-1": {"power_w": draw(st.floats(0, 100)), "swath_m": draw(st.floats(1, 100))}}
        doc["vehicles"][0]["payloads"] = [*doc["vehicles"][0]["payloads"], "laser-1"]
    return doc


@SETTINGS
@given(missions())
def test_valid_missions_round_trip(doc):
    m = Mission.model_validate(doc)
    assert [v.id for v in m.vehicles] == [v["id"] for v in doc["vehicles"]]
    assert [t.id for t in m.tasks] == [t["id"] for t in doc["tasks"]]
    dumped = m.model_dump(mode="json", exclude_none=True)
    again = Mission.model_validate(dumped)
    assert again == m
    assert Mission.model_validate_json(json.dumps(dumped)) == m
    assert Mission.model_validate_json(m.model_dump_json()) == m
    assert again.model_dump(mode="json", exclude_none=True) == dumped


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _paths(x, prefix=()):
    yield prefix
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _paths(v, (*prefix, i))


BASE = load_example("paper-example.json")
BASE_PATHS = list(_paths(BASE))[1:]


def _only_validation_errors(value) -> None:
    with contextlib.suppress(ValidationError):
        Mission.model_validate(value)


@SETTINGS
@given(json_values)
def test_garbage_raises_only_validation_error(value):
    _only_validation_errors(value)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(BASE_PATHS), json_values), min_size=1, max_size=4))
def test_a_valid_mission_with_garbage_in_it_raises_only_validation_error(edits):
    doc = copy.deepcopy(BASE)
    for path, value in edits:
        node = doc
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed the way there
    _only_validation_errors(doc)


@SETTINGS
@given(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_garbage_text_raises_only_validation_error(raw):
    with contextlib.suppress(ValidationError):
        Mission.model_validate_json(raw)
