#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine (apt packages, ONNX Runtime for the optional tracker) and
# runs every test: unit tests, the pipeline on synthetic clips, the service over real HTTP
# with a real SQLite file, the restart tests and the dashboard in headless Chromium.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# Release: the tests measure real clips, and the optimised engine is what users run.
cargo test --release --locked
