#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine (apt packages, ONNX Runtime for the optional tracker) and
# runs every test: unit tests, the pipeline on synthetic clips, the service over real HTTP
# with a real SQLite file, the restart tests, the dashboard in headless Chromium, and the
# scale-out test against a throwaway PostgreSQL and S3 store (scripts/test-backends.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# Style and lints first: they fail fast. Skipped, with a note, where the toolchain lacks them.
if cargo fmt --version >/dev/null 2>&1; then
  cargo fmt --check
else
  echo "test.sh: rustfmt not installed; formatting not checked" >&2
fi
if cargo clippy --version >/dev/null 2>&1; then
  cargo clippy --release --locked --all-targets -- -D warnings
else
  echo "test.sh: clippy not installed; lints not checked" >&2
fi
# Throwaway PostgreSQL and S3 (moto) for the scale-out tests, which read the SPINRATE_TEST_*
# variables this exports (without them those tests skip). Under /tmp rather than target/: as
# root the cluster runs as the `postgres` user, which must be able to reach its directory.
BACKENDS_DIR="$(mktemp -d "${TMPDIR:-/tmp}/spinrate-test-backends.XXXXXX")"
trap 'scripts/test-backends.sh stop "$BACKENDS_DIR"; rm -rf "$BACKENDS_DIR"' EXIT
# Two steps: `eval "$(…)"` alone would hide a failed start from `set -e`.
backends_env="$(scripts/test-backends.sh start "$BACKENDS_DIR")"
eval "$backends_env"
# Release: the tests measure real clips, and the optimised engine is what users run.
cargo test --release --locked
# The service tests again, against the shared backend: each server on a fresh PostgreSQL
# database and S3 prefix (tests/service_support), so both job stores and both blob stores
# pass the same tests.
SPINRATE_TEST_BACKEND=shared cargo test --release --locked \
  --test service_http --test service_pictures --test service_limits --test service_warnings \
  --test service_access --test service_restart
