# Runs the spinrate service with a named volume for its data directory.
# From the repository root, create the first API key (the token is printed once), then start:
#   docker compose -f docker/compose.yaml run --rm --entrypoint spinrate spinrate \
#       keys create --name ops --admin
#   docker compose -f docker/compose.yaml up --build
# (The container listens on 0.0.0.0, so it needs keys; it refuses to start without one.)
services:
  spinrate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: spinrate:latest
    ports:
      - "127.0.0.1:8080:8080"
    environment:
      # Every `spinrate serve` flag has a SPINRATE_* variable; these are the usual ones.
      SPINRATE_QUEUE_CAPACITY: "64"
      SPINRATE_MAX_UPLOAD_BYTES: "209715200"
      SPINRATE_JOB_TIMEOUT_SECS: "300"
      SPINRATE_SHUTDOWN_GRACE_SECS: "30"
      RUST_LOG: "info"
    volumes:
      - spinrate-data:/var/lib/spinrate/data
    # Longer than the service's own shutdown grace, so running jobs can finish on `docker stop`.
    stop_grace_period: 45s
    restart: unless-stopped

volumes:
  spinrate-data:
