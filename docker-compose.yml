# PostgreSQL + API + worker (scale with `docker compose up --scale worker=3`) + simulator feed.
# Required: POSTGRES_PASSWORD in the environment or an .env file.
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: shm
      POSTGRES_DB: shm
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U shm -d shm"]
      interval: 5s
      timeout: 3s
      retries: 20

  migrate:
    build: .
    command: ["shm", "migrate"]
    environment:
      SHM_DATABASE_URL: postgresql+psycopg://shm:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/shm
    depends_on:
      db:
        condition: service_healthy

  api:
    build: .
    command: ["shm", "serve", "--no-worker", "--no-migrate", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      SHM_DATABASE_URL: postgresql+psycopg://shm:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/shm
    ports:
      - "8000:8000"
    depends_on:
      db:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully

  worker:
    build: .
    command: ["shm", "worker"]
    environment:
      SHM_DATABASE_URL: postgresql+psycopg://shm:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/shm
    depends_on:
      db:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    stop_grace_period: 60s

  simulator:
    build: .
    command: ["shm-sim", "feed", "--url", "http://api:8000", "--register", "--name", "compose-sim",
              "--count", "100000", "--rate", "1", "--quiet"]
    depends_on:
      api:
        condition: service_healthy

volumes:
  pgdata:
