# Pierside in an ops room: the app and PostgreSQL 16 (see docs/deployment.md).
#   cp pierside.env.example pierside.env   # then set the tokens and the database password
#   docker compose up -d --build
# The app listens on 0.0.0.0 inside its container (it refuses to without an operator token) and is
# published on the host's loopback only: put a TLS reverse proxy in front to serve it further.
name: pierside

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
    environment:
      PIERSIDE_HOST: 0.0.0.0
      PIERSIDE_PORT: "8000"
      PIERSIDE_DATA_DIR: /data
      PIERSIDE_DATABASE_URL: postgresql://pierside:${PIERSIDE_DB_PASSWORD}@db:5432/pierside
      PIERSIDE_MAX_SOLVES: "2"
      PIERSIDE_MAX_QUEUE: "4"
    volumes:
      - appdata:/data
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/api/health"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 30s
    networks: [backend]

volumes:
  pgdata:
  appdata:

networks:
  backend:
