# syntax=docker/dockerfile:1
# spinrate service image: build on Debian 12 (bookworm) against its FFmpeg 5.1, run on
# bookworm-slim with only the FFmpeg runtime libraries.
#
#   docker compose -f docker/compose.yaml up --build      (from the repository root)
#   docker build -f docker/Dockerfile -t spinrate .       (same, without compose)

FROM rust:1.95-bookworm AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      pkg-config clang libclang-dev \
      libavcodec-dev libavformat-dev libavutil-dev libswscale-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
# The registry and target caches only speed up rebuilds; the binary is copied out of the
# cached target directory within the same step.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin spinrate \
 && install -m 0755 target/release/spinrate /usr/local/bin/spinrate

FROM debian:bookworm-slim AS runtime
# FFmpeg 5.1 runtime libraries (the -dev packages' counterparts) and curl for the health check.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      libavcodec59 libavformat59 libavutil57 libswscale6 curl ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /var/lib/spinrate --shell /usr/sbin/nologin spinrate \
 && mkdir -p /var/lib/spinrate/data \
 && chown -R spinrate:spinrate /var/lib/spinrate
COPY --from=build /usr/local/bin/spinrate /usr/local/bin/spinrate
USER spinrate
WORKDIR /var/lib/spinrate
ENV SPINRATE_LISTEN=0.0.0.0:8080 \
    SPINRATE_DATA_DIR=/var/lib/spinrate/data \
    SPINRATE_LOG_FORMAT=json
# SQLite database, uploaded clips and per-job artifacts.
VOLUME ["/var/lib/spinrate/data"]
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
# SIGTERM: stop taking jobs, let running ones finish (SPINRATE_SHUTDOWN_GRACE_SECS, default 30).
STOPSIGNAL SIGTERM
ENTRYPOINT ["spinrate", "serve"]
