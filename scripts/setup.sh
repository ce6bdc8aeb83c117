#!/usr/bin/env bash
# Installs everything spinrate needs to build, run and test on a fresh Debian 12 machine.
# Idempotent: safe to run again. Run as root (or with sudo available).
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

APT_PACKAGES=(
  # --- build: FFmpeg bindings (ffmpeg-next builds against Debian's FFmpeg 5.1 with bindgen)
  pkg-config clang libclang-dev
  libavcodec-dev libavformat-dev libavutil-dev libswscale-dev
  # --- tests: the ffmpeg CLI encodes synthetic clips
  ffmpeg
  # --- service area
  sqlite3 curl
  # --- dashboard area: headless browser tests
  chromium chromium-driver
  # --- onnx area
  python3-pip unzip
  # --- scale-out tests: a throwaway PostgreSQL 15 cluster (server and psql; see
  # scripts/test-backends.sh) and a venv for moto, the S3 stand-in. The Debian package also
  # creates a cluster `main` on port 5432 (started where an init system runs); the tests do
  # not use it and it does no harm (`pg_ctlcluster 15 main stop` stops it).
  postgresql python3-venv
)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install the Rust toolchain (rustup, Rust ≥ 1.92) first" >&2
  exit 1
fi

# --- onnx area: ONNX Runtime shared library and the onnx Python package (optional tracker)
bash scripts/setup-onnx.sh

# --- scale-out tests: moto's S3 server in .venv-tools (scripts/test-backends.sh starts it)
bash scripts/setup-test-backends.sh

echo "setup: done"
