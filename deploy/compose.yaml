# aogplan on several containers: PostgreSQL, two service replicas behind an nginx reverse
# proxy, two job workers. Only PostgreSQL keeps state (the `pgdata` volume): checkpoints and
# scene images live in the database too, and each container's /data is a disposable cache.
#
#   export POSTGRES_PASSWORD=... AOGPLAN_SECRET_KEY=... AOGPLAN_ADMIN_PASSWORD=...
#   docker compose -f deploy/compose.yaml up -d --build
#   open http://localhost:8080/login          (docs/deploy.md: scaling, TLS, upgrades)
#
# Written with care but never run here (no Docker engine on the development machines).

name: aogplan

x-aogplan: &aogplan
  build:
    context: ..
    dockerfile: Dockerfile
  image: aogplan:latest
  restart: unless-stopped
  networks: [backend]
  environment: &aogplan-env
    AOGPLAN_ENVIRONMENT: production
    # The password goes into a URL: percent-encode characters such as @ : / in it.
    AOGPLAN_DATABASE_URL: postgresql+psycopg://aogplan:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/aogplan
    # One secret for every replica: a session signed by one must verify on the other.
    AOGPLAN_SECRET_KEY: ${AOGPLAN_SECRET_KEY:?set AOGPLAN_SECRET_KEY (32+ random characters)}
    # `init` migrates once; replicas starting together must not all run migrations.
    AOGPLAN_MIGRATE_ON_START: "false"
    AOGPLAN_DATA_DIR: /data
  depends_on:
    init:
      condition: service_completed_successfully

services:
  postgres:
    image: postgres:16-alpine
    restart: unless-stopped
    networks: [backend]
    environment:
      POSTGRES_DB: aogplan
      POSTGRES_USER: aogplan
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U aogplan -d aogplan"]
      interval: 5s
      timeout: 5s
      retries: 20

  # One-shot: migrate the schema, then create the first admin if nobody exists yet.
  init:
    <<: *aogplan
    restart: "no"
    environment:
      <<: *aogplan-env
      AOGPLAN_ADMIN_PASSWORD: ${AOGPLAN_ADMIN_PASSWORD:-}
    command:
      - sh
      - -c
      - >-
        aogplan db upgrade &&
        if [ -n "$$AOGPLAN_ADMIN_PASSWORD" ] && aogplan users list | grep -q "no users yet"; then
        printf '%s\n' "$$AOGPLAN_ADMIN_PASSWORD" | aogplan users create-admin --password-stdin;
        fi
    healthcheck:
      disable: true
    depends_on:
      postgres:
        condition: service_healthy

  # The web service: UI, REST API, POST /plan. Each replica loads the active models once
  # from the database and follows activations (model_poll_seconds).
  web:
    <<: *aogplan
    deploy:
      replicas: 2
    environment:
      <<: *aogplan-env
      # Jobs run on the workers below, not in the web processes.
      AOGPLAN_WORKER_IN_PROCESS: "false"
      # The proxy's address: only it may say who the client is (X-Forwarded-For) and that
      # the request came over HTTPS (X-Forwarded-Proto).
      AOGPLAN_TRUSTED_PROXIES: 172.30.0.10
    command: ["aogplan", "serve", "--host", "0.0.0.0", "--port", "8000"]
    expose: ["8000"]
    # The image's HEALTHCHECK asks GET /healthz.

  # Background jobs (training, generation, evaluation), claimed from the queue in PostgreSQL.
  worker:
    <<: *aogplan
    deploy:
      replicas: 2
    command: ["aogplan", "worker"]
    # SIGTERM hands the running job back to the queue; allow a training epoch to finish.
    stop_grace_period: 60s
    healthcheck:
      disable: true  # no HTTP server here; a dead worker's lease expires and its job moves on

  proxy:
    image: nginx:1.27-alpine
    restart: unless-stopped
    networks:
      backend:
        ipv4_address: 172.30.0.10
    ports:
      - "8080:80"
    volumes:
      - ./nginx.conf:/etc/nginx/conf.d/default.conf:ro
    depends_on:
      web:
        condition: service_healthy

networks:
  backend:
    ipam:
      config:
        - subnet: 172.30.0.0/24

volumes:
  pgdata:
