# Pierside: the console and the API in one image. Two stages:
#   console - Node builds the offline console into frontend/dist
#   runtime - Python 3.11 with the backend installed, the PDDL domain and the built console
# Build:  docker build -t pierside .        Run: see docker-compose.yml and docs/deployment.md

FROM node:20-bookworm-slim AS console
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim-bookworm AS runtime
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
# curl only for the container health check
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --home-dir /home/pierside --uid 10001 pierside
WORKDIR /app
COPY backend/ /app/backend/
RUN pip install /app/backend && rm -rf /app/backend/build
COPY domains/ /app/domains/
COPY --from=console /src/frontend/dist/ /app/frontend/dist/
RUN mkdir -p /data && chown pierside:pierside /data
ENV PIERSIDE_HOST=0.0.0.0 \
    PIERSIDE_PORT=8000 \
    PIERSIDE_DATA_DIR=/data \
    PIERSIDE_DOMAINS_DIR=/app/domains \
    PIERSIDE_FRONTEND_DIST=/app/frontend/dist
USER pierside
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8000/api/health || exit 1
CMD ["python", "-m", "pierside.api"]
