# weldvision on PostgreSQL, with a Rerun viewer every stream and calibration is logged to.
# Cannot be run on the development machines (no Docker engine); tests/e2e/packaging.rs checks the
# Dockerfile's package lists, and scripts/test runs the same store suite on Debian's PostgreSQL.
#
#   WELDVISION_ADMIN_TOKEN=$(openssl rand -hex 24) docker compose -f docker/compose.yaml up
#   dashboard and API: http://localhost:8080/   Rerun viewer: http://localhost:9090/
services:
  weldvision:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
    environment:
      WELDVISION_ADDR: 0.0.0.0:8080
      WELDVISION_DATA: /var/lib/weldvision
      # Models and calibration images in PostgreSQL: more replicas of this service can share it.
      DATABASE_URL: postgres://weldvision:weldvision@postgres:5432/weldvision
      WELDVISION_IMAGES_IN_DB: "true"
      WELDVISION_TOKENS: admin:${WELDVISION_ADMIN_TOKEN:?set WELDVISION_ADMIN_TOKEN}
      WELDVISION_RERUN_URL: rerun+http://rerun:9876/proxy
      WELDVISION_LOG_FORMAT: json
    # `docker compose stop` sends SIGTERM: the service drains (/readyz 503, new streams and
    # writes refused with 503 and Retry-After) while open streams go on to their stop, for up to
    # its --drain-seconds (60 by default), then exits; give it that long before SIGKILL.
    stop_grace_period: 75s
    # Readiness, not liveness: a draining replica reads unhealthy, so a proxy that follows the
    # health state (e.g. Traefik, or HAProxy with `option httpchk GET /readyz`) stops sending it
    # new streams. curl is in the image.
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/readyz"]
      interval: 5s
      timeout: 3s
      retries: 2
      start_period: 30s
    volumes:
      # Rerun recordings (.rrd) only; the models are in PostgreSQL.
      - weldvision-data:/var/lib/weldvision
    depends_on:
      postgres:
        condition: service_healthy
      rerun:
        condition: service_started
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: weldvision
      POSTGRES_PASSWORD: weldvision
      POSTGRES_DB: weldvision
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "weldvision"]
      interval: 5s
      retries: 10
  rerun:
    # The Rerun CLI of the SDK's version (0.36), serving its web viewer (bundled in the wheel, no
    # CDN) and the gRPC proxy the service logs to.
    image: python:3.11-slim-bookworm
    command: >
      sh -c 'pip install --no-cache-dir "rerun-sdk==0.36.*" && rerun analytics disable &&
      exec rerun --serve-web --bind 0.0.0.0 --port 9876 --web-viewer-port 9090 --server-memory-limit 2GB'
    ports:
      - "9090:9090"
      - "9876:9876"
volumes:
  weldvision-data:
  postgres-data:
