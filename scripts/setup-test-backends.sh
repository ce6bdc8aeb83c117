#!/usr/bin/env bash
# Installs what the scale-out tests' S3 stand-in needs: moto's server (`moto[server]`, which
# also brings boto3, used by the tests to list the bucket) into the venv .venv-tools/, so that
# scripts/test-backends.sh finds .venv-tools/bin/moto_server and .venv-tools/bin/python.
# A venv because Debian 12's python refuses system-wide pip installs (PEP 668), and it works
# the same with any other python3 (pyenv's, say). PostgreSQL itself comes from apt
# (scripts/setup.sh). Idempotent: does nothing when the pinned version is already in place.
# Needs python3 with the venv module (Debian: python3-venv).
set -euo pipefail
cd "$(dirname "$0")/.."

MOTO_VERSION="5.2.7"
VENV=".venv-tools"

if "$VENV/bin/python" -c "import boto3, moto, sys; sys.exit(0 if moto.__version__ == '$MOTO_VERSION' else 1)" 2>/dev/null \
  && [ -x "$VENV/bin/moto_server" ]; then
  echo "setup-test-backends: moto $MOTO_VERSION already in $VENV"
  exit 0
fi

# A venv left by another python (moved, upgraded, removed) cannot be repaired in place.
if [ -d "$VENV" ] && ! "$VENV/bin/python" -c 'import sys' 2>/dev/null; then
  rm -rf "$VENV"
fi
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "moto[server]==$MOTO_VERSION"
echo "setup-test-backends: installed moto $MOTO_VERSION into $VENV"
