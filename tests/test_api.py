"""The HTTP API through FastAPI's TestClient: every route of the contract and the extra ones, bad
inputs, auth and roles, limits, security headers, CORS, the static mount, planner containment.
Missions/plans CRUD and persistence run on SQLite and on PostgreSQL."""

from __future__ import annotations

import asyncio
import copy
import json
import multiprocessing as mp
import os
import stat
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import pg_cluster
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from conftest import load_example, random_mission
from pierside.api import solver_pool
from pierside.api.app import MAX_BODY_BYTES, create_app
from pierside.api.deps import require_operator
from pierside.config import load_settings
from pierside.core.engines import registry

TOKEN = "op-" + "t" * 29
OBSERVER = "obs-" + "o" * 28
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PAPER = load_example("paper-example.json")
# a mission LPG-TD finds no plan for in a long time: what cancellation and capacity tests need
HARD = random_mission(40, 3, seed=1)


def settings_for(tmp_path: Path, db_url: str | None = None, **env: str):
    e = {"PIERSIDE_DATA_DIR": str(tmp_path / "data"), "PIERSIDE_OPERATOR_TOKEN": TOKEN, **env}
    if db_url:
        e["PIERSIDE_DATABASE_URL"] = db_url
    return load_settings(e)


@contextmanager
def api(tmp_path: Path, db_url: str | None = None, **env: str) -> Iterator[TestClient]:
    with TestClient(create_app(settings_for(tmp_path, db_url, **env))) as c:
        yield c


@pytest.fixture
def client(tmp_path) -> Iterator[TestClient]:
    with api(tmp_path) as c:
        yield c


@pytest.fixture(params=["sqlite", "postgres"])
def db_url(request) -> Iterator[str | None]:
    if request.param == "sqlite":
        yield None
        return
    url = pg_cluster.fresh_database()
    yield url
    pg_cluster.drop_database(url)


def snapshot(c: TestClient) -> tuple:
    """Everything stored, as the API shows it."""
    missions = c.get("/api/missions").json()
    full = {m["id"]: c.get(f"/api/missions/{m['id']}").json() for m in missions}
    plans = {m["id"]: c.get(f"/api/missions/{m['id']}/plans").json() for m in missions}
    return missions, full, plans


def create(c: TestClient, doc: dict | None = None) -> str:
    r = c.post("/api/missions", json=doc or PAPER, headers=AUTH)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def locs(r) -> list[list]:
    return [d["loc"] for d in r.json()["detail"]]


# -- system routes ----------------------------------------------------------------------------
def test_health_payloads_engines_whoami(tmp_path):
    with api(tmp_path, PIERSIDE_OBSERVER_TOKEN=OBSERVER) as c:
        h = c.get("/api/health")
        assert h.status_code == 200
        body = h.json()
        assert body["can_plan"] is True and body["status"] == "ok" and body["schema_version"] >= 3
        assert body["engines"]["fleet"] is True
        assert body["planner_load"]["slots"] == 2

        p = c.get("/api/payloads").json()
        assert {"sidescan", "multibeam", "edgetech", "camera", "ctd"} <= set(p)
        assert p["sidescan"]["power_w"] == 4 and p["sidescan"]["swath_m"] == 30
        assert p["camera"]["power_w"] == 50 and p["edgetech"]["swath_m"] == 50

        e = c.get("/api/engines").json()
        names = {x["name"]: x for x in e["engines"]}
        assert {"fleet", "lpg"} <= set(names)
        assert all(isinstance(x["available"], bool) and x["detail"] for x in e["engines"])
        assert names["lpg"]["available"] is True, names["lpg"]
        assert e["auto"] in {n for n, x in names.items() if x["available"]}

        assert c.get("/api/auth/whoami").json() == {"role": "anonymous"}
        assert c.get("/api/auth/whoami", headers=AUTH).json() == {"role": "operator"}
        assert c.get("/api/auth/whoami", headers={"Authorization": f"Bearer {OBSERVER}"}).json() == {
            "role": "observer"}
        assert c.get("/api/auth/whoami", headers={"Authorization": "Bearer nope"}).json() == {"role": "anonymous"}
        assert c.get("/api/auth/whoami", headers={"Authorization": f"Basic {TOKEN}"}).json() == {"role": "anonymous"}


def test_coverage(client):
    area = PAPER["tasks"][0]["area"]
    r = client.post("/api/coverage", json={"area": area, "payload": "sidescan", "speed_mps": 1.5})
    assert r.status_code == 200, r.text
    cov = r.json()
    assert cov["coverage"] >= 0.99 and cov["lines"] >= 1 and cov["area_m2"] > 10_000
    assert cov["duration_s"] == pytest.approx(cov["path_length_m"] / 1.5)
    assert len(cov["path"]) >= 2 and all(-9 < p[0] < -8 and 41 < p[1] < 42 for p in cov["path"])
    narrow = client.post("/api/coverage", json={"area": area, "payload": "camera"}).json()
    assert narrow["path_length_m"] > cov["path_length_m"]  # a 5 m swath flies more lines than 30 m
    bad = client.post("/api/coverage", json={"area": area, "payload": "laser"})
    assert bad.status_code == 422 and ["body", "payload"] in locs(bad)


# -- missions and plans, on both stores -------------------------------------------------------
def test_missions_crud(tmp_path, db_url):
    with api(tmp_path, db_url) as c:
        assert c.get("/api/missions").json() == []
        mid = create(c)
        assert mid.startswith("m-")
        got = c.get(f"/api/missions/{mid}").json()
        assert got["id"] == mid and got["mission"]["name"] == PAPER["name"]
        assert [v["id"] for v in got["mission"]["vehicles"]] == ["auv-1", "auv-2"]
        assert got["mission"]["settings"] == {"communicate_s": 60.0, "sample_s": 60.0, "keep_out_margin_m": 10.0}  # defaults filled in
        other = create(c, {**PAPER, "name": "second"})
        listed = {m["id"]: m for m in c.get("/api/missions").json()}
        assert set(listed) == {mid, other}
        assert listed[mid]["vehicles"] == 2 and listed[mid]["tasks"] == len(PAPER["tasks"])
        assert len(c.get("/api/missions", params={"limit": 1}).json()) == 1

        changed = copy.deepcopy(PAPER)
        changed["name"] = "renamed"
        changed["vehicles"][0]["battery_wh"] = 650
        r = c.put(f"/api/missions/{mid}", json=changed, headers=AUTH)
        assert r.status_code == 200
        again = c.get(f"/api/missions/{mid}").json()
        assert again["mission"]["name"] == "renamed" and again["mission"]["vehicles"][0]["battery_wh"] == 650
        assert again["created_at"] == got["created_at"] and again["updated_at"] >= got["updated_at"]

        assert c.put("/api/missions/m-nope", json=PAPER, headers=AUTH).status_code == 404
        assert c.get("/api/missions/m-nope").status_code == 404
        assert c.get("/api/missions/m-nope/plans").status_code == 404
        assert c.post("/api/missions/m-nope/plans", json={}, headers=AUTH).status_code == 404
        assert c.delete(f"/api/missions/{other}", headers=AUTH).status_code == 204
        assert c.get(f"/api/missions/{other}").status_code == 404
        assert c.delete(f"/api/missions/{other}", headers=AUTH).status_code == 404
        assert [m["id"] for m in c.get("/api/missions").json()] == [mid]


def test_plans_and_persistence(tmp_path, db_url, oracle):
    with api(tmp_path, db_url) as c:
        mid = create(c)
        r = c.post(f"/api/missions/{mid}/plans", json={"engine": "auto", "time_limit_s": 2}, headers=AUTH)
        assert r.status_code == 201, r.text
        plan = r.json()
        assert plan["status"] == "solved" and plan["mission_id"] == mid and plan["steps"]
        assert plan["engine"] == c.get("/api/engines").json()["auto"]
        assert oracle(PAPER, plan) == []
        for s in plan["steps"]:
            assert s["from"] in plan["locations"] and s["to"] in plan["locations"]
        assert c.get(f"/api/plans/{plan['id']}").json() == plan
        texts = c.get(f"/api/plans/{plan['id']}/pddl").json()
        assert "(define (domain" in texts["domain"].lower() and "(:goal" in texts["problem"].lower()
        assert texts["plan"] and "(" in texts["plan"]
        assert c.get("/api/plans/p-nope").status_code == 404
        assert c.get("/api/plans/p-nope/pddl").status_code == 404
    # a restart (new app, same data) keeps the mission and the plan
    with api(tmp_path, db_url) as c:
        assert c.get(f"/api/plans/{plan['id']}").json() == plan
        assert c.get(f"/api/missions/{mid}").json()["mission"]["name"] == PAPER["name"]
        assert [p["id"] for p in c.get(f"/api/missions/{mid}/plans").json()] == [plan["id"]]


def test_plan_with_lpg_and_list(client, oracle):
    mid = create(client)
    auto = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH).json()
    r = client.post(f"/api/missions/{mid}/plans", json={"engine": "lpg", "time_limit_s": 20}, headers=AUTH)
    assert r.status_code == 201, r.text
    lpg = r.json()
    assert lpg["status"] == "solved" and lpg["engine"] == "lpg"
    assert oracle(PAPER, lpg) == []
    texts = client.get(f"/api/plans/{lpg['id']}/pddl").json()
    assert texts["engine_plan"] and texts["plan"] and texts["domain"] and texts["problem"]
    listed = client.get(f"/api/missions/{mid}/plans").json()
    assert {p["id"] for p in listed} == {auto["id"], lpg["id"]}
    by_id = {p["id"]: p for p in listed}
    assert by_id[lpg["id"]]["engine"] == "lpg" and by_id[lpg["id"]]["makespan_s"] == pytest.approx(lpg["makespan_s"])
    # an empty body means the defaults
    d = client.post(f"/api/missions/{mid}/plans", headers=AUTH)
    assert d.status_code == 201 and d.json()["status"] == "solved"


def test_valid_but_unsolvable_mission_is_stored_and_diagnosed(client):
    doc = copy.deepcopy(PAPER)
    doc["tasks"].append({"id": "deep-area", "type": "sample", "payload": "edgetech", "point": [-8.705, 41.184]})
    mid = create(client, doc)
    assert client.get(f"/api/missions/{mid}").status_code == 200
    r = client.post(f"/api/missions/{mid}/plans", json={"time_limit_s": 2}, headers=AUTH)
    assert r.status_code == 201
    plan = r.json()
    assert plan["status"] == "unsolvable" and plan["steps"] == []
    diag = plan["diagnosis"]
    assert diag and diag["summary"]
    assert any(i["kind"] == "no_vehicle_with_payload" and i["task"] == "deep-area" for i in diag["issues"])
    assert "deep-area" in diag["infeasible_tasks"] and diag["relaxations"]
    assert client.get(f"/api/plans/{plan['id']}").json()["status"] == "unsolvable"


# -- bad inputs -------------------------------------------------------------------------------
def _mut(f) -> dict:
    d = copy.deepcopy(PAPER)
    f(d)
    return d


BOWTIE = [[[-8.706, 41.183], [-8.704, 41.1842], [-8.704, 41.183], [-8.706, 41.1842], [-8.706, 41.183]]]
BAD_MISSIONS = {
    "unknown task payload": (_mut(lambda d: d["tasks"][0].update(payload="laser")), ["tasks", 0, "payload"]),
    "unknown vehicle payload": (_mut(lambda d: d["vehicles"][0]["payloads"].append("laser")),
                                ["vehicles", 0, "payloads"]),
    "self-intersecting polygon": (_mut(lambda d: d["tasks"][0]["area"].update(coordinates=BOWTIE)),
                                  ["tasks", 0, "survey", "area"]),
    "negative speed": (_mut(lambda d: d["vehicles"][0].update(speed_mps=-1.0)), ["vehicles", 0, "speed_mps"]),
    "zero speed": (_mut(lambda d: d["vehicles"][1].update(speed_mps=0)), ["vehicles", 1, "speed_mps"]),
    "duplicate vehicle id": (_mut(lambda d: d["vehicles"][1].update(id="auv-1")), ["vehicles", 1, "id"]),
    "duplicate task id": (_mut(lambda d: d["tasks"][1].update(id=d["tasks"][0]["id"])), ["tasks", 1, "id"]),
    "task id = vehicle id": (_mut(lambda d: d["tasks"][0].update(id="auv-2")), ["tasks", 0, "id"]),
    "longitude out of range": (_mut(lambda d: d["vehicles"][0].update(depot=[200.0, 41.0])),
                               ["vehicles", 0, "depot"]),
    "latitude out of range": (_mut(lambda d: d["tasks"][2].update(point=[-8.7, 89.0])),
                              ["tasks", 2, "sample", "point"]),
    "negative battery": (_mut(lambda d: d["vehicles"][0].update(battery_wh=-5)), ["vehicles", 0, "battery_wh"]),
    "no vehicles": (_mut(lambda d: d.update(vehicles=[])), ["vehicles"]),
    "unknown field": (_mut(lambda d: d.update(colour="red")), ["colour"]),
    "missing name": (_mut(lambda d: d.pop("name")), ["name"]),
    "open ring": (_mut(lambda d: d["tasks"][0]["area"]["coordinates"][0].pop()),
                  ["tasks", 0, "survey", "area", "coordinates"]),
    "string speed": (_mut(lambda d: d["vehicles"][0].update(speed_mps="fast")), ["vehicles", 0, "speed_mps"]),
}


def test_bad_missions_are_422_naming_the_field_and_change_nothing(client):
    mid = create(client)
    client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH)
    before = snapshot(client)
    for name, (doc, loc) in BAD_MISSIONS.items():
        for method, url in (("post", "/api/missions"), ("put", f"/api/missions/{mid}")):
            r = client.request(method, url, json=doc, headers=AUTH)
            assert r.status_code == 422, (name, method, r.text)
            assert ["body", *loc] in locs(r), (name, method, locs(r))
            assert all(d["msg"] for d in r.json()["detail"])
    assert snapshot(client) == before


RAW_BAD = {
    "NaN": (json.dumps(PAPER).replace('"speed_mps": 1.0', '"speed_mps": NaN', 1), ["vehicles", 0, "speed_mps"]),
    "Infinity": (json.dumps(PAPER).replace('"battery_wh": 700', '"battery_wh": Infinity', 1),
                 ["vehicles", 0, "battery_wh"]),
    "NaN coordinate": (json.dumps(PAPER).replace("-8.704,", "NaN,", 1), ["vehicles", 0, "depot"]),
}


def test_raw_bodies_nan_and_not_json(client):
    mid = create(client)
    before = snapshot(client)
    for name, (text, loc) in RAW_BAD.items():
        assert "NaN" in text or "Infinity" in text
        for method, url in (("post", "/api/missions"), ("put", f"/api/missions/{mid}")):
            r = client.request(method, url, content=text, headers={**AUTH, "content-type": "application/json"})
            assert r.status_code == 422, (name, r.text)
            assert any(x[: len(loc) + 1] == ["body", *loc] for x in locs(r)), (name, locs(r))
    for text in ("{not json", "", "[1, 2", "\x00\x01", '{"name": "x", "vehicles": [}'):
        r = client.post("/api/missions", content=text, headers={**AUTH, "content-type": "application/json"})
        assert 400 <= r.status_code < 500 and r.status_code != 404, (text, r.status_code)
        assert r.status_code == 422 and all(x[0] == "body" for x in locs(r)), r.text
    r = client.put(f"/api/missions/{mid}", content="{not json", headers={**AUTH, "content-type": "application/json"})
    assert r.status_code == 422
    assert snapshot(client) == before


def test_too_large_bodies_are_413(client):
    mid = create(client)
    before = snapshot(client)
    big = json.dumps({**PAPER, "name": "x" * (MAX_BODY_BYTES + 10)})
    for method, url in (("post", "/api/missions"), ("put", f"/api/missions/{mid}")):
        r = client.request(method, url, content=big, headers={**AUTH, "content-type": "application/json"})
        assert r.status_code == 413, r.status_code

    def chunks():  # no Content-Length: the limit counts what arrives
        for _ in range(MAX_BODY_BYTES // 65536 + 2):
            yield b" " * 65536

    r = client.post("/api/missions", content=chunks(), headers={**AUTH, "content-type": "application/json"})
    assert r.status_code == 413
    r = client.post("/api/missions", content=b"{}", headers={**AUTH, "content-type": "application/json",
                                                             "content-length": "abc"})
    assert 400 <= r.status_code < 500
    assert snapshot(client) == before


def test_bad_plan_requests(client):
    mid = create(client)
    before = snapshot(client)
    for body, loc in (({"engine": "warp-drive"}, ["body", "engine"]), ({"time_limit_s": 0}, ["body", "time_limit_s"]),
                      ({"time_limit_s": -3}, ["body", "time_limit_s"]), ({"time_limit_s": 301}, ["body", "time_limit_s"]),
                      ({"time_limit_s": "soon"}, ["body", "time_limit_s"]), ({"speed": 1}, ["body", "speed"])):
        r = client.post(f"/api/missions/{mid}/plans", json=body, headers=AUTH)
        assert r.status_code == 422, (body, r.text)
        assert loc in locs(r), (body, locs(r))
    r = client.post(f"/api/missions/{mid}/plans", content='{"time_limit_s": NaN}',
                    headers={**AUTH, "content-type": "application/json"})
    assert r.status_code == 422 and ["body", "time_limit_s"] in locs(r)
    unknown = client.post(f"/api/missions/{mid}/plans", json={"engine": "warp-drive"}, headers=AUTH)
    assert "warp-drive" in unknown.json()["detail"][0]["msg"]
    assert snapshot(client) == before


# -- auth -------------------------------------------------------------------------------------
def _all_routes(routes) -> Iterator:
    for r in routes:
        inner = getattr(r, "original_router", None)  # FastAPI's included routers
        if inner is not None:
            yield from _all_routes(inner.routes)
        else:
            yield r


def _mutating_routes(app) -> list[tuple[str, str]]:
    out = []
    for r in _all_routes(app.routes):
        if any(getattr(d, "dependency", None) is require_operator for d in getattr(r, "dependencies", [])):
            out.extend((m, r.path) for m in sorted(r.methods - {"HEAD"}))
    return out


def test_every_mutating_route_needs_the_operator_token(tmp_path):
    with api(tmp_path, PIERSIDE_OBSERVER_TOKEN=OBSERVER) as c:
        mid = create(c)
        pid = c.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH).json()["id"]
        routes = _mutating_routes(c.app)
        have = set(routes)
        for must in (("POST", "/api/missions"), ("PUT", "/api/missions/{mission_id}"),
                     ("DELETE", "/api/missions/{mission_id}"), ("POST", "/api/missions/{mission_id}/plans"),
                     ("POST", "/api/plans/{plan_id}/cancel")):
            assert must in have, must
        # every route that writes: POST/PUT/PATCH/DELETE under /api, bar pure computations
        pure = {"/api/coverage"}
        for r in _all_routes(c.app.routes):
            methods = (getattr(r, "methods", None) or set()) & {"POST", "PUT", "PATCH", "DELETE"}
            if r.path.startswith("/api/") and r.path not in pure and not r.path.startswith("/api/tools/"):
                for m in methods:
                    assert (m, r.path) in have, f"{m} {r.path} does not require the operator token"
        before = snapshot(c)
        ids = {"mission_id": mid, "plan_id": pid, "execution_id": "e-none", "vehicle": "auv-1", "id": pid}
        for method, path in routes:
            url = path.format(**ids)
            for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": f"Bearer {OBSERVER}"},
                            {"Authorization": TOKEN}, {"Authorization": f"Bearer {TOKEN}x"}):
                r = c.request(method, url, json=PAPER if method in ("POST", "PUT") else None, headers=headers)
                assert r.status_code == 401, (method, url, headers, r.status_code)
                assert r.headers.get("www-authenticate") == "Bearer"
        assert snapshot(c) == before


def test_tokens_file_rotation_and_revocation(tmp_path):
    with api(tmp_path, PIERSIDE_OBSERVER_TOKEN=OBSERVER) as c:
        data = tmp_path / "data"
        tokens = data / "tokens.json"
        new_op, new_obs = "rotated-operator-" + "x" * 20, "rotated-observer-" + "y" * 20

        def who(tok: str) -> str:
            return c.get("/api/auth/whoami", headers={"Authorization": f"Bearer {tok}"}).json()["role"]

        def write(doc: object, bump: int) -> None:
            tokens.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
            st = tokens.stat()
            os.utime(tokens, ns=(st.st_atime_ns, st.st_mtime_ns + bump * 1_000_000_000))

        assert who(new_op) == "anonymous"
        write({"operator": [new_op], "observer": [new_obs, "short"]}, 1)
        assert who(new_op) == "operator" and who(new_obs) == "observer" and who(TOKEN) == "operator"
        assert who("short") == "anonymous"  # too short to be a token
        mid = c.post("/api/missions", json=PAPER, headers={"Authorization": f"Bearer {new_op}"})
        assert mid.status_code == 201
        # revoke the environment's token without a restart
        write({"operator": [new_op], "revoked": [TOKEN]}, 2)
        assert who(TOKEN) == "anonymous" and who(new_obs) == "anonymous" and who(OBSERVER) == "observer"
        assert c.post("/api/missions", json=PAPER, headers=AUTH).status_code == 401
        # a broken file keeps the last good reading
        write("{broken", 3)
        assert who(new_op) == "operator" and who(TOKEN) == "anonymous"
        # removing the file drops its tokens
        tokens.unlink()
        assert who(new_op) == "anonymous" and who(TOKEN) == "operator"


def test_reads_off_loopback_need_a_token(tmp_path):
    # the app is only built, never bound: the check depends on the configured host
    with api(tmp_path, PIERSIDE_HOST="0.0.0.0", PIERSIDE_OBSERVER_TOKEN=OBSERVER) as c:
        mid = create(c)
        obs = {"Authorization": f"Bearer {OBSERVER}"}
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/auth/whoami").json() == {"role": "anonymous"}
        for url in ("/api/missions", f"/api/missions/{mid}", f"/api/missions/{mid}/plans", "/api/engines",
                    "/api/payloads"):
            assert c.get(url).status_code == 401, url
            assert c.get(url, headers={"Authorization": "Bearer wrong"}).status_code == 401, url
            assert c.get(url, headers=obs).status_code == 200, url
            assert c.get(url, headers=AUTH).status_code == 200, url
        # observers read but do not write
        assert c.delete(f"/api/missions/{mid}", headers=obs).status_code == 401
        with pytest.raises(WebSocketDisconnect), c.websocket_connect(f"/ws/missions/{mid}/progress") as ws:
            ws.receive_json()
        with c.websocket_connect(f"/ws/missions/{mid}/progress?token={OBSERVER}") as ws:
            c.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH)
            assert ws.receive_json()["type"] == "started"
            _leave(ws)


def test_loopback_allows_anonymous_reads_and_progress(client):
    mid = create(client)
    assert client.get("/api/missions").status_code == 200
    with client.websocket_connect(f"/ws/missions/{mid}/progress") as ws:
        r = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH)
        seen, makespans = [], []
        while True:
            m = ws.receive_json()
            seen.append(m["type"])
            if m["type"] == "progress":
                makespans.append(m["makespan_s"])
            if m["type"] == "done":
                break
        assert seen[0] == "started" and m["plan_id"] == r.json()["id"] and m["status"] == "solved"
        # anytime: every improvement is published, each better than the one before, the last one kept
        assert makespans and makespans == sorted(makespans, reverse=True)
        assert r.json()["makespan_s"] == pytest.approx(makespans[-1], abs=1.0)
        _leave(ws)


def _leave(ws) -> None:
    """Close from our side and let the app's handler finish: the progress stream never ends by itself,
    and TestClient's exit races an app still running (a CancelledError out of its portal)."""
    ws.close()
    time.sleep(0.3)


# -- headers, CORS, static files --------------------------------------------------------------
def test_security_headers_and_no_cors(client):
    for r in (client.get("/api/health"), client.get("/api/missions/m-nope"), client.get("/"),
              client.post("/api/missions", json={})):
        assert r.headers["x-content-type-options"] == "nosniff"
        assert r.headers["x-frame-options"] == "DENY"
        assert r.headers["referrer-policy"] == "no-referrer"
        assert "frame-ancestors 'none'" in r.headers["content-security-policy"]
        assert "default-src 'self'" in r.headers["content-security-policy"]
    evil = {"Origin": "http://evil.example", "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "authorization, content-type"}
    pre = client.options("/api/missions", headers=evil)
    assert "access-control-allow-origin" not in pre.headers
    assert "access-control-allow-credentials" not in pre.headers
    assert pre.status_code >= 400 or pre.status_code == 200 and not pre.content
    r = client.get("/api/missions", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def _asgi_get(app, raw_path: bytes) -> tuple[int, bytes]:
    """A request with exactly this path, as a raw socket would send it (clients normalise '..')."""
    path = raw_path.split(b"?")[0].decode("latin-1")
    from urllib.parse import unquote

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET", "scheme": "http",
             "path": unquote(path), "raw_path": raw_path, "query_string": b"", "root_path": "",
             "headers": [(b"host", b"testserver")], "client": ("127.0.0.1", 1), "server": ("testserver", 80)}
    out: dict = {"body": b""}

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(msg):
        if msg["type"] == "http.response.start":
            out["status"] = msg["status"]
        elif msg["type"] == "http.response.body":
            out["body"] += msg.get("body", b"")

    # in a thread of its own: another test may have left an event loop running in this one
    t = threading.Thread(target=lambda: asyncio.run(app(scope, receive, send)))
    t.start()
    t.join(30)
    return out["status"], out["body"]


def test_static_mount_never_serves_files_outside_it(tmp_path):
    dist = tmp_path / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text("<!doctype html><title>console</title>")
    (dist / "assets" / "app.js").write_text("console.log(1)")
    secret = "TOP-SECRET-" + "z" * 10
    (tmp_path / "secret.txt").write_text(secret)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "operator-token").write_text(secret)
    with api(tmp_path, PIERSIDE_FRONTEND_DIST=str(dist)) as c:
        assert c.get("/").status_code == 200 and "console" in c.get("/").text
        assert c.get("/assets/app.js").text == "console.log(1)"
        app = c.app
        for raw in (b"/../../etc/passwd", b"/../secret.txt", b"/%2e%2e/secret.txt", b"/%2e%2e/%2e%2e/etc/passwd",
                    b"/assets/../../secret.txt", b"/assets/%2e%2e/%2e%2e/secret.txt", b"/..%2fsecret.txt",
                    b"/%2e%2e%2fsecret.txt", b"/assets/..%2f..%2fdata%2foperator-token", b"//etc/passwd",
                    b"/../data/operator-token", b"/%252e%252e/secret.txt", b"/etc/passwd", b"/..\\secret.txt"):
            status, body = _asgi_get(app, raw)
            assert status == 404, (raw, status)
            assert secret.encode() not in body and b"root:" not in body, raw
        # and through the client too
        for p in ("/%2e%2e/secret.txt", "/assets/%2e%2e/%2e%2e/secret.txt", "/..%2f..%2fetc%2fpasswd"):
            r = c.get(p)
            assert r.status_code == 404 and secret not in r.text and "root:" not in r.text, p


# -- planner containment, cancellation, capacity ----------------------------------------------
def _plans_of(c: TestClient, mid: str) -> list[dict]:
    return c.get(f"/api/missions/{mid}/plans").json()


def _wait_for_solving(c: TestClient, mid: str, timeout: float = 30.0) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        solving = [p for p in _plans_of(c, mid) if p["status"] == "solving"]
        if solving:
            return solving[0]["id"]
        time.sleep(0.1)
    raise AssertionError("no plan started solving")


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with suppress(OSError):
            out |= {int(x) for x in (task / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def test_cancel_a_running_solve_kills_the_planner(client):
    mid = create(client, HARD)
    result: dict = {}

    def solve() -> None:
        result["r"] = client.post(f"/api/missions/{mid}/plans", json={"engine": "lpg", "time_limit_s": 120},
                                  headers=AUTH)

    t = threading.Thread(target=solve)
    t.start()
    try:
        _cancel_checks(client, mid, t, result)
    finally:
        _stop_background(client, t)


def _stop_background(c: TestClient, t: threading.Thread) -> None:
    """A failed assertion must not leave a two-minute solve behind."""
    if t.is_alive():
        for pid in list(c.app.state.pierside.pool._running):  # noqa: SLF001
            c.app.state.pierside.pool.cancel(pid)
        t.join(30)


def _cancel_checks(client: TestClient, mid: str, t: threading.Thread, result: dict) -> None:
    pid = _wait_for_solving(client, mid)
    r = client.get(f"/api/plans/{pid}")
    assert r.status_code == 202 and r.json() == {"id": pid, "status": "solving"}
    assert client.get(f"/api/plans/{pid}/pddl").status_code == 409
    # find the solve's process and LPG under it
    pool = client.app.state.pierside.pool
    t0 = time.monotonic()
    lpg: set[int] = set()
    while time.monotonic() - t0 < 30 and not lpg:
        running = pool._running.get(pid)  # noqa: SLF001
        if running is not None and running.proc.pid:
            lpg = _children(running.proc.pid)
        time.sleep(0.2)
    assert lpg, "the solve never started LPG"
    assert client.post(f"/api/plans/{pid}/cancel").status_code == 401
    c = client.post(f"/api/plans/{pid}/cancel", headers=AUTH)
    assert c.status_code == 202 and c.json()["id"] == pid
    t.join(30)
    assert not t.is_alive()
    plan = result["r"].json()
    assert result["r"].status_code == 201 and plan["id"] == pid
    assert plan["status"] == "error" and "cancel" in plan["message"]
    assert client.get(f"/api/plans/{pid}").json()["status"] == "error"
    # LPG went with it (it would otherwise run for its full CPU limit)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 15 and any(_alive(p) for p in lpg):
        time.sleep(0.2)
    assert not any(_alive(p) for p in lpg), "LPG outlived its cancelled solve"
    assert client.post(f"/api/plans/{pid}/cancel", headers=AUTH).status_code == 409
    assert client.post("/api/plans/p-nope/cancel", headers=AUTH).status_code == 404


def test_over_capacity_is_503_with_retry_after(tmp_path):
    with api(tmp_path, PIERSIDE_MAX_SOLVES="1", PIERSIDE_MAX_QUEUE="0") as c:
        hard, easy = create(c, HARD), create(c)
        t = threading.Thread(target=lambda: c.post(f"/api/missions/{hard}/plans",
                                                   json={"engine": "lpg", "time_limit_s": 60}, headers=AUTH))
        t.start()
        try:
            _capacity_checks(c, hard, easy, t)
        finally:
            _stop_background(c, t)


def _capacity_checks(c: TestClient, hard: str, easy: str, t: threading.Thread) -> None:
    pid = _wait_for_solving(c, hard)
    before = snapshot(c)
    r = c.post(f"/api/missions/{easy}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH)
    assert r.status_code == 503
    assert int(r.headers["retry-after"]) >= 1
    assert c.get("/api/health").json()["planner_load"]["running"] == 1
    assert snapshot(c) == before  # the refused request left no plan behind
    assert c.post(f"/api/plans/{pid}/cancel", headers=AUTH).status_code == 202
    t.join(30)
    # capacity is back
    r = c.post(f"/api/missions/{easy}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=AUTH)
    assert r.status_code == 201 and r.json()["status"] == "solved"


def _limits_probe(q) -> None:
    import resource

    solver_pool._limit_child(10.0)  # noqa: SLF001
    got = {name: resource.getrlimit(getattr(resource, name))[0]
           for name in ("RLIMIT_AS", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_CORE")}
    try:
        blob = bytearray(solver_pool.CHILD_MEMORY_BYTES + 1024**3)
        got["allocated"] = len(blob)
    except MemoryError:
        got["allocated"] = 0
    q.put(got)


def test_solve_children_are_limited():
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_limits_probe, args=(q,))
    p.start()
    got = q.get(timeout=30)
    p.join(10)
    assert got["RLIMIT_AS"] == solver_pool.CHILD_MEMORY_BYTES
    assert got["RLIMIT_CPU"] == solver_pool.child_cpu_limit_s(10.0) > 10
    assert got["RLIMIT_FSIZE"] == solver_pool.CHILD_FILE_BYTES and got["RLIMIT_CORE"] == 0
    assert got["allocated"] == 0  # more than the limit cannot be had


def test_missing_or_broken_lpg_binary_is_reported(tmp_path, monkeypatch, client):
    mid = create(client)
    garbage = tmp_path / "fake-lpg"
    garbage.write_text("#!/bin/sh\necho 'hello, I am not a planner'\nexit 3\n")
    garbage.chmod(garbage.stat().st_mode | stat.S_IXUSR)
    for path, words in ((tmp_path / "missing-lpg", "missing"), (garbage, "unexpected")):
        monkeypatch.setenv("PIERSIDE_LPG_BINARY", str(path))
        engines = {e["name"]: e for e in client.get("/api/engines").json()["engines"]}
        assert engines["lpg"]["available"] is False and words in engines["lpg"]["detail"], engines["lpg"]
        h = client.get("/api/health")
        assert h.status_code == 200 and h.json()["engines"]["lpg"] is False and h.json()["can_plan"] is True
        assert client.get("/api/engines").json()["auto"] != "lpg"
        r = client.post(f"/api/missions/{mid}/plans", json={"engine": "lpg"}, headers=AUTH)
        assert r.status_code == 422 and ["body", "engine"] in locs(r)
        assert "cannot run" in r.json()["detail"][0]["msg"]
    monkeypatch.delenv("PIERSIDE_LPG_BINARY")
    engines = {e["name"]: e for e in client.get("/api/engines").json()["engines"]}
    assert engines["lpg"]["available"] is True  # re-probed when the setting changed back


def test_health_is_503_when_nothing_can_plan(client, monkeypatch):
    monkeypatch.setattr(registry, "_probe_all", lambda: (registry.EngineInfo("lpg", False, "broken", ""),))
    registry.refresh()
    try:
        r = client.get("/api/health")
        assert r.status_code == 503 and r.json()["can_plan"] is False
    finally:
        monkeypatch.undo()
        registry.refresh()
    assert client.get("/api/health").status_code == 200


# -- the published schema ---------------------------------------------------------------------
def _component(schemas: dict, name: str) -> dict:
    for key in (name, f"{name}-Input", f"{name}-Output"):
        if key in schemas:
            return schemas[key]
    raise AssertionError(f"no schema {name} in {sorted(schemas)}")


def test_openapi_has_the_contract(client):
    doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    for method, path in (("get", "/api/health"), ("get", "/api/payloads"), ("post", "/api/missions"),
                         ("get", "/api/missions"), ("get", "/api/missions/{mission_id}"),
                         ("put", "/api/missions/{mission_id}"), ("delete", "/api/missions/{mission_id}"),
                         ("post", "/api/missions/{mission_id}/plans"), ("get", "/api/missions/{mission_id}/plans"),
                         ("get", "/api/plans/{plan_id}"), ("get", "/api/plans/{plan_id}/pddl"),
                         ("post", "/api/plans/{plan_id}/cancel"), ("get", "/api/engines"), ("post", "/api/coverage"),
                         ("get", "/api/auth/whoami"), ("get", "/api/systems")):
        assert method in paths.get(path, {}), f"{method.upper()} {path} missing from the OpenAPI schema"
    for method, path in (("post", "/api/plans/{plan_id}/executions"), ("get", "/api/executions"),
                         ("get", "/api/executions/{execution_id}"), ("get", "/api/executions/{execution_id}/events"),
                         ("post", "/api/executions/{execution_id}/abort"),
                         ("post", "/api/executions/{execution_id}/replan"),
                         ("get", "/api/plans/{plan_id}/vehicles/{vehicle}/imc"), ("get", "/api/plans/{plan_id}/evaluate")):
        assert method in paths.get(path, {}), f"{method.upper()} {path} missing"
    s = doc["components"]["schemas"]
    assert {"name", "imc_id", "address", "last_heard_s", "position", "depth_m", "op_mode", "plan"} <= set(
        _component(s, "ImcSystem")["properties"])  # contract v1.1, GET /api/systems
    assert {"state", "plan_id", "man_id"} <= set(_component(s, "ImcPlanState")["properties"])
    assert {"name", "vehicles", "payloads", "tasks", "settings"} <= set(_component(s, "Mission")["properties"])
    assert {"id", "depot", "position", "speed_mps", "battery_wh", "move_w", "payloads"} <= set(
        _component(s, "Vehicle")["properties"])
    assert {"id", "type", "payload", "area"} <= set(_component(s, "SurveyTask")["properties"])
    assert {"id", "type", "payload", "point", "duration_s"} <= set(_component(s, "SampleTask")["properties"])
    assert {"communicate_s", "sample_s"} <= set(_component(s, "Settings")["properties"])
    assert {"id", "mission_id", "status", "engine", "makespan_s", "solve_time_s", "locations", "steps",
            "diagnosis"} <= set(_component(s, "PlanDocument")["properties"])
    step = _component(s, "PlanStep")["properties"]
    assert {"vehicle", "action", "task", "from", "to", "start_s", "duration_s", "energy_wh", "path"} <= set(step)
    assert {"engine", "time_limit_s"} <= set(_component(s, "PlanRequest")["properties"])
    assert set(_component(s, "PlanDocument")["properties"]["status"]["enum"]) >= {
        "solved", "unsolvable", "timeout", "error"}
    plan_post = paths["/api/missions/{mission_id}/plans"]["post"]
    assert {"201", "401", "422", "503"} <= set(plan_post["responses"])
    assert {"201", "401", "422"} <= set(paths["/api/missions"]["post"]["responses"])


def _resolve(doc: dict, ref: str) -> dict:
    assert ref.startswith("#/"), ref
    node = doc
    for part in ref[2:].split("/"):
        node = node[part.replace("~1", "/").replace("~0", "~")]
    return node


def test_openapi_links_lead_from_what_creates_to_what_uses_it(client):
    doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    want = {
        "/api/missions": {("get", "/api/missions/{mission_id}"), ("put", "/api/missions/{mission_id}"),
                          ("delete", "/api/missions/{mission_id}"), ("post", "/api/missions/{mission_id}/plans")},
        "/api/missions/{mission_id}/plans": {("get", "/api/plans/{plan_id}"),
                                             ("post", "/api/plans/{plan_id}/executions"),
                                             ("get", "/api/plans/{plan_id}/vehicles/{vehicle}/imc")},
    }
    for source, targets in want.items():
        links = paths[source]["post"]["responses"]["201"]["links"]
        got = set()
        for link in links.values():
            op = _resolve(doc, link["operationRef"])  # every link points at an operation that exists
            names = {p["name"] for p in op.get("parameters", []) if p["in"] == "path"}
            assert names == set(link["parameters"]), link  # and fills every path parameter it has
            _, path, method = link["operationRef"].rsplit("/", 2)
            got.add((method, path.replace("~1", "/").replace("~0", "~")))
        assert targets <= got, (source, targets - got)


@pytest.mark.parametrize("bad", ["x" * 65, "m%00a", "-m", "m%20x", "%C3%A9t%C3%A9"])
def test_ids_out_of_their_bounds_are_422_naming_the_parameter(client, bad):
    for method, path, name in (("GET", f"/api/missions/{bad}", "mission_id"),
                               ("PUT", f"/api/missions/{bad}", "mission_id"),
                               ("DELETE", f"/api/missions/{bad}", "mission_id"),
                               ("GET", f"/api/missions/{bad}/plans", "mission_id"),
                               ("GET", f"/api/plans/{bad}", "plan_id"),
                               ("GET", f"/api/plans/{bad}/pddl", "plan_id")):
        r = client.request(method, path, headers=AUTH, json=PAPER if method == "PUT" else None)
        assert r.status_code == 422, (method, path, r.status_code, r.text)
        assert ["path", name] in [d["loc"] for d in r.json()["detail"]], r.json()


def test_prefer_p90_returns_the_most_robust_valid_candidate(tmp_path):
    """Earlier plans are candidates; asking for p90 returns the one that is best in the sea. One
    candidate is the LPG plan with every step 15 min late (valid, and worse in any sea), so a ranking
    turned upside down would pick it."""
    from fastapi.testclient import TestClient

    from pierside.api.app import create_app
    from pierside.config import load_settings
    from pierside.core.checker import check_plan
    from pierside.execution import robustness
    from pierside.models.mission import Mission
    from pierside.models.plan import PlanDocument

    settings = load_settings({"PIERSIDE_DATA_DIR": str(tmp_path), "PIERSIDE_OPERATOR_TOKEN": "t0k"})
    h = {"Authorization": "Bearer t0k"}
    mission = Mission.model_validate(load_example("paper-example.json"))
    with TestClient(create_app(settings)) as c:
        mid = c.post("/api/missions", json=load_example("paper-example.json"), headers=h).json()["id"]
        lpg = c.post(f"/api/missions/{mid}/plans", json={"engine": "lpg", "time_limit_s": 5}, headers=h).json()
        assert lpg["status"] == "solved"
        late = PlanDocument.model_validate({
            **lpg, "id": "p-late", "makespan_s": lpg["makespan_s"] + 900,
            "steps": [{**st, "start_s": st["start_s"] + 900} for st in lpg["steps"]]})
        assert check_plan(mission, late).valid
        c.app.state.pierside.store.save_plan(late.model_dump(mode="json", by_alias=True))
        r = c.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1, "prefer": "p90",
                                                      "robust_runs": 8}, headers=h)
        assert r.status_code == 201
        best = r.json()
        rob = best["robustness"]
        assert rob["candidates"] == 3 and rob["rank"] == 1 and rob["runs"] == 8
        assert rob["p90_makespan_s"] >= rob["p50_makespan_s"] >= best["makespan_s"] * 0.9
        ids = [p["id"] for p in c.get(f"/api/missions/{mid}/plans", headers=h).json() if p["status"] == "solved"]
        assert len(ids) == 3 and best["id"] in ids and best["id"] != "p-late"
        assert set(rob["preferred_over"].split(", ")) == set(ids) - {best["id"]}
        # evaluated on their own (same seeds, same sea), the chosen plan is the best of the three
        key = {}
        for pid in ids:
            doc = PlanDocument.model_validate(c.get(f"/api/plans/{pid}", headers=h).json())
            rep = robustness.evaluate(doc, mission, runs=8, seeds=list(range(1, 9)), sea="realistic")
            key[pid] = (round(rep["p90_makespan_s"], 1), round(rep["p50_makespan_s"], 1), doc.makespan_s)
        assert key[best["id"]][0] == rob["p90_makespan_s"]
        assert key[best["id"]] == min(key.values()) and key[best["id"]] < key["p-late"], key
        # the choice is stored with its evaluation
        assert c.get(f"/api/plans/{best['id']}", headers=h).json()["robustness"] == rob
        bad = c.post(f"/api/missions/{mid}/plans", json={"prefer": "p99"}, headers=h)
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "prefer"
