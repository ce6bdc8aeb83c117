# spinrate on more than one machine, on one Docker host: PostgreSQL holds the jobs and the
# job queue, an S3-compatible store holds the clips and pictures, two API processes behind one
# load balancer take uploads and answer queries, and any number of workers measure.
#
# From the repository root:
#   docker compose -f docker/compose.scale.yaml build
#   docker compose -f docker/compose.scale.yaml run --rm keys                  # prints an admin token, once
#   docker compose -f docker/compose.scale.yaml up -d --scale worker=3
#   curl -H "Authorization: Bearer $TOKEN" -F video=@clip.mp4 http://127.0.0.1:8080/v1/jobs
# More keys, the same way: `… run --rm keys create --name phone-app`, `… run --rm keys list`.
# Until a key exists the API services refuse to start (they listen on 0.0.0.0, so they need
# keys) and compose restarts them; they come up once `run --rm keys` has been run.
#
# Passwords: set SPINRATE_DB_PASSWORD and SPINRATE_S3_SECRET_KEY (in the shell or a .env file
# next to this one) for anything but a trial; the defaults below are for trying it out.
#
# The S3 store is MinIO rather than moto (motoserver/moto, which the tests use): moto keeps
# every object in memory and loses them when it restarts, MinIO stores them on a volume. MinIO
# stopped publishing images for its community edition in October 2025 and Docker Hub's
# minio/minio and minio/mc are gone; quay.io still serves the last ones, pinned here. Any other
# S3-compatible store (AWS S3, Garage, SeaweedFS, Ceph RGW) works the same: point
# --s3-endpoint and the AWS_* variables at it (for AWS itself, drop --s3-endpoint).

x-spinrate: &spinrate
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: spinrate:latest
  environment: &spinrate-env
    # Credentials for the object store, read as the AWS SDK does.
    AWS_ACCESS_KEY_ID: ${SPINRATE_S3_ACCESS_KEY:-spinrate}
    AWS_SECRET_ACCESS_KEY: ${SPINRATE_S3_SECRET_KEY:-spinrate-secret}
    AWS_REGION: us-east-1
    SPINRATE_DATABASE_URL: postgres://spinrate:${SPINRATE_DB_PASSWORD:-spinrate}@postgres:5432/spinrate
    SPINRATE_BLOB_STORE: s3://spinrate/clips
    AWS_ENDPOINT_URL: http://minio:9000
    SPINRATE_LOG_FORMAT: json
    RUST_LOG: info
  # The image's data directory (an anonymous volume per container) is only local scratch
  # here: uploads being received and clips being measured. Every container has its own.
  depends_on: &spinrate-deps
    postgres:
      condition: service_healthy
    bucket:
      condition: service_completed_successfully
  # Longer than the service's own shutdown grace, so running jobs can finish on `docker stop`.
  stop_grace_period: 45s
  restart: unless-stopped

x-api: &api
  <<: *spinrate
  # The image's entrypoint is `spinrate serve`; --workers 0: this process only takes uploads
  # and answers queries, the `worker` service measures.
  command:
    - --listen=0.0.0.0:8080
    - --data-dir=/var/lib/spinrate/data
    - --workers=0
    - --database-url=postgres://spinrate:${SPINRATE_DB_PASSWORD:-spinrate}@postgres:5432/spinrate
    - --blob-store=s3://spinrate/clips
    - --s3-endpoint=http://minio:9000
    - --s3-region=us-east-1
  environment:
    <<: *spinrate-env
    SPINRATE_QUEUE_CAPACITY: "256"
    SPINRATE_MAX_UPLOAD_BYTES: "209715200"
  # The image's health check (GET /healthz on 8080) applies.

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: spinrate
      POSTGRES_PASSWORD: ${SPINRATE_DB_PASSWORD:-spinrate}
      POSTGRES_DB: spinrate
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "spinrate", "-d", "spinrate"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  minio:
    image: quay.io/minio/minio:RELEASE.2025-09-07T16-13-09Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${SPINRATE_S3_ACCESS_KEY:-spinrate}
      MINIO_ROOT_PASSWORD: ${SPINRATE_S3_SECRET_KEY:-spinrate-secret}
    volumes:
      - minio-data:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  # One-shot: creates the bucket (the service never creates buckets) and exits.
  bucket:
    image: quay.io/minio/mc:RELEASE.2025-08-13T08-35-41Z
    depends_on:
      minio:
        condition: service_healthy
    environment:
      MINIO_ROOT_USER: ${SPINRATE_S3_ACCESS_KEY:-spinrate}
      MINIO_ROOT_PASSWORD: ${SPINRATE_S3_SECRET_KEY:-spinrate-secret}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        mc alias set store http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD"
        && mc mb --ignore-existing store/spinrate
    restart: "no"

  # `docker compose -f docker/compose.scale.yaml run --rm keys [create|list|revoke …]`: the
  # keys command against the shared database (the schema is applied if it is not there yet).
  # Not started by `up` (profile `tools`).
  keys:
    <<: *spinrate
    profiles: ["tools"]
    entrypoint: ["spinrate", "keys"]
    command: ["create", "--name", "ops", "--admin"]
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      disable: true
    restart: "no"

  api-1:
    <<: *api

  api-2:
    <<: *api

  # Measurement workers, no HTTP: `up --scale worker=N` runs N of them, on this host or, with
  # the same database URL and store, on any other machine.
  worker:
    <<: *spinrate
    entrypoint: ["spinrate", "worker"]
    command:
      - --data-dir=/var/lib/spinrate/data
      - --database-url=postgres://spinrate:${SPINRATE_DB_PASSWORD:-spinrate}@postgres:5432/spinrate
      - --blob-store=s3://spinrate/clips
      - --s3-endpoint=http://minio:9000
      - --s3-region=us-east-1
      # Jobs measured at once in this container [default: its CPU cores].
      # - --workers=2
    # Nothing listens: the image's HTTP health check does not apply.
    healthcheck:
      disable: true

  # The one port clients use: round robin over the API services that answer /readyz.
  lb:
    image: caddy:2
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - ./Caddyfile.scale:/etc/caddy/Caddyfile:ro
      - caddy-data:/data
    depends_on:
      - api-1
      - api-2
    restart: unless-stopped

volumes:
  postgres-data:
  minio-data:
  caddy-data:
