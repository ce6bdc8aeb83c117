#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine (apt packages, ONNX Runtime for the optional tracker) and
# runs every test: unit tests, the pipeline on synthetic clips, the service over real HTTP
# with a real SQLite file, the restart tests and the dashboard in headless Chromium.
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
# Release: the tests measure real clips, and the optimised engine is what users run.
cargo test --release --locked
