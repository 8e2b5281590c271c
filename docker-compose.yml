# Pierside in an ops room (see docs/deployment.md): PostgreSQL 16, two servers, two solve workers and
# one address in front (Caddy, a maintained reverse proxy that spreads requests and WebSockets over
# the servers and stops sending to one that fails its health check).
#   cp pierside.env.example pierside.env   # then set the tokens
#   echo "PIERSIDE_DB_PASSWORD=..." > .env  # the database password
#   docker compose up -d --build
# The servers listen on 0.0.0.0 inside their containers (they refuse to without an operator token)
# and publish nothing: the proxy is the one address, published on the host's loopback by default
# (PIERSIDE_PUBLISH / PIERSIDE_SITE serve it further, with TLS: docs/deployment.md).
# More servers or workers: copy a block (app2, worker2) under a new name; a worker needs only the
# database. Every server and worker of one deployment shares PIERSIDE_DATABASE_URL.
name: pierside

x-server: &server
  build:
    context: .
    dockerfile: Dockerfile
  image: pierside:latest
  restart: unless-stopped
  depends_on:
    db:
      condition: service_healthy
  env_file:
    - pierside.env
  environment: &server-env
    PIERSIDE_HOST: 0.0.0.0
    PIERSIDE_PORT: "8000"
    PIERSIDE_DATA_DIR: /data
    PIERSIDE_DATABASE_URL: postgresql://pierside:${PIERSIDE_DB_PASSWORD}@db:5432/pierside
    # solves go to the workers, the bus and the executions are shared through the database
    PIERSIDE_CLUSTER: "1"
    PIERSIDE_MAX_QUEUE: "4"
  volumes:
    - appdata:/data
  # a server given SIGTERM leaves a snapshot of its executions and hands them over
  stop_grace_period: 20s
  healthcheck:
    test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/api/health"]
    interval: 15s
    timeout: 5s
    retries: 3
    start_period: 30s
  networks: [backend]

x-worker: &worker
  build:
    context: .
    dockerfile: Dockerfile
  image: pierside:latest  # the servers' image: the same planners
  restart: unless-stopped
  depends_on:
    db:
      condition: service_healthy
  command: ["python", "-m", "pierside.cli", "worker"]
  environment:
    PIERSIDE_DATABASE_URL: postgresql://pierside:${PIERSIDE_DB_PASSWORD}@db:5432/pierside
    PIERSIDE_WORKER_SLOTS: "2"  # one solve per core the container gets
  # SIGTERM: the solves under way end (at most their limit) before the worker leaves
  stop_grace_period: 40s
  networks: [backend]

services:
  db:
    image: postgres:16-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_DB: pierside
      POSTGRES_USER: pierside
      POSTGRES_PASSWORD: ${PIERSIDE_DB_PASSWORD:?set PIERSIDE_DB_PASSWORD in .env or the environment}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pierside -d pierside"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    networks: [backend]

  app:
    <<: *server

  app2:
    <<: *server

  worker1:
    <<: *worker

  worker2:
    <<: *worker

  proxy:
    image: caddy:2.8-alpine
    restart: unless-stopped
    depends_on:
      app:
        condition: service_healthy
      app2:
        condition: service_healthy
    environment:
      PIERSIDE_SITE: ${PIERSIDE_SITE:-:80}
    volumes:
      - ./deploy/Caddyfile:/etc/caddy/Caddyfile:ro
      - caddydata:/data
    ports:
      - "${PIERSIDE_PUBLISH:-127.0.0.1}:8000:80"
    networks: [backend]

volumes:
  pgdata:
  appdata:
  caddydata:

networks:
  backend:
