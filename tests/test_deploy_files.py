"""The deployment files, checked without a Docker engine: the compose file parses and wires the app to
PostgreSQL with health checks, volumes and its settings; the Dockerfile has its two stages."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_services_health_volumes_and_settings():
    doc = compose()
    services = doc["services"]
    assert set(services) >= {"app", "db"}
    db, app = services["db"], services["app"]
    assert re.fullmatch(r"postgres:16(\.\d+)?(-[a-z]+)?", db["image"]), db["image"]
    for svc in (db, app):
        hc = svc["healthcheck"]
        assert hc["test"] and hc["interval"] and hc["retries"] >= 1
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    assert "/api/health" in " ".join(app["healthcheck"]["test"])
    assert app["depends_on"]["db"]["condition"] == "service_healthy"
    # named volumes for both, declared at the top level
    named = set(doc["volumes"])
    db_vol = db["volumes"][0].split(":")
    app_vol = app["volumes"][0].split(":")
    assert db_vol[0] in named and db_vol[1] == "/var/lib/postgresql/data"
    assert app_vol[0] in named and app_vol[1] == app["environment"]["PIERSIDE_DATA_DIR"]
    env = app["environment"]
    assert env["PIERSIDE_HOST"] == "0.0.0.0"
    assert env["PIERSIDE_DATABASE_URL"].startswith("postgresql://") and "@db:5432/" in env["PIERSIDE_DATABASE_URL"]
    assert "PIERSIDE_OPERATOR_TOKEN" not in env  # comes from the env file, never from the compose file
    assert app["env_file"] == ["pierside.env"]
    example = (ROOT / "pierside.env.example").read_text()
    assert re.search(r"^PIERSIDE_OPERATOR_TOKEN=", example, re.M)
    # the database password is interpolated from the environment, never written here
    assert "${PIERSIDE_DB_PASSWORD" in db["environment"]["POSTGRES_PASSWORD"]
    # the servers publish nothing: the proxy is the one address, on the host's loopback by default
    assert "ports" not in app
    assert app["build"]["context"] == "." and app["build"]["dockerfile"] == "Dockerfile"


def test_compose_two_servers_two_workers_one_proxy():
    services = compose()["services"]
    assert {"app", "app2", "worker1", "worker2", "proxy"} <= set(services)
    app, app2 = services["app"], services["app2"]
    assert app2 == app  # the same server twice
    assert app["environment"]["PIERSIDE_CLUSTER"] == "1"
    url = app["environment"]["PIERSIDE_DATABASE_URL"]
    for name in ("worker1", "worker2"):
        w = services[name]
        assert w["command"][-1] == "worker" and "pierside.cli" in w["command"]
        assert w["environment"]["PIERSIDE_DATABASE_URL"] == url  # one database for all
        assert w["depends_on"]["db"]["condition"] == "service_healthy"
        assert "ports" not in w and "env_file" not in w  # a worker needs no token and opens no port
        assert int(w["environment"]["PIERSIDE_WORKER_SLOTS"]) >= 1
    proxy = services["proxy"]
    assert re.fullmatch(r"caddy:2(\.\d+)*(-alpine)?", proxy["image"]), proxy["image"]
    assert {proxy["depends_on"][s]["condition"] for s in ("app", "app2")} == {"service_healthy"}
    assert [str(p) for p in proxy["ports"]] == ["${PIERSIDE_PUBLISH:-127.0.0.1}:8000:80"]
    mount = next(v for v in proxy["volumes"] if v.endswith(":/etc/caddy/Caddyfile:ro"))
    caddyfile = (ROOT / mount.split(":")[0]).read_text()
    assert re.search(r"reverse_proxy app:8000 app2:8000", caddyfile)
    assert "health_uri /api/health" in caddyfile
    # no access log: WebSockets carry the token in their query
    assert not re.search(r"^\s*log\b", caddyfile, re.M)


def test_dockerfile_stages():
    text = (ROOT / "Dockerfile").read_text()
    stages = re.findall(r"^FROM\s+(\S+)\s+AS\s+(\S+)", text, re.M | re.I)
    assert [name for _, name in stages] == ["console", "runtime"]
    assert stages[0][0].startswith("node:20") and stages[1][0].startswith("python:3.11")
    assert "npm ci" in text and "npm run build" in text
    assert re.search(r"COPY --from=console /src/frontend/dist/? /app/frontend/dist", text)
    assert re.search(r"^COPY domains/ /app/domains/", text, re.M)
    assert "pip install /app/backend" in text
    assert "PIERSIDE_DOMAINS_DIR=/app/domains" in text and "PIERSIDE_FRONTEND_DIST=/app/frontend/dist" in text
    assert re.search(r'^CMD \["python", "-m", "pierside\.api"\]', text, re.M)
    assert re.search(r"^USER (?!root)\S+", text, re.M)  # not as root
    assert "HEALTHCHECK" in text
    # what the stages copy exists in the repo
    for path in ("frontend/package.json", "frontend/package-lock.json", "backend/pyproject.toml",
                 "domains/auv.pddl"):
        assert (ROOT / path).is_file(), path
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert {".venv", "frontend/node_modules", "data", "pierside.env"} <= set(ignored)


def test_no_deployment_file_echoes_a_token():
    """The container passes the tokens to the server through its environment and nothing else: no
    command, health check or entry point interpolates them (which would put them in `ps`, logs or
    the image's history)."""
    for name in ("docker-compose.yml", "Dockerfile", "pierside.env.example"):
        text = (ROOT / name).read_text()
        for var in ("PIERSIDE_OPERATOR_TOKEN", "PIERSIDE_OBSERVER_TOKEN"):
            assert not re.search(r"\$\{?" + var, text), f"{name} interpolates {var}"
        assert not re.search(r"\b(echo|printf|print)\b.*PIERSIDE_\w*TOKEN", text), name
    app = compose()["services"]["app"]
    assert not any("TOKEN" in k for k in app["environment"]), app["environment"]
