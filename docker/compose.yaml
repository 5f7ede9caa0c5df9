# weldvision with PostgreSQL beside it. Cannot be run on the development machines (no Docker
# engine). The PostgreSQL store arrives with the shop-floor issue; until then the service keeps
# its models in SQLite on the weldvision-data volume and PostgreSQL stands ready for it.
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
    volumes:
      - weldvision-data:/var/lib/weldvision
    depends_on:
      postgres:
        condition: service_healthy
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
volumes:
  weldvision-data:
  postgres-data:
