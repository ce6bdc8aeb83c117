#!/usr/bin/env bash
# Installs what the optional ONNX flow tracker needs, for running it and for its tests:
#   - the ONNX Runtime shared library, taken from the `onnxruntime` wheel on PyPI, into
#     .tools/onnxruntime/libonnxruntime.so (the crate loads it at run time: `ort` is built with
#     `load-dynamic`, so nothing is downloaded at build time);
#   - the `onnx` Python package, which the test suite uses to build its small flow models.
# Idempotent: does nothing when both are already in place. Needs python3 with pip and unzip.
set -euo pipefail
cd "$(dirname "$0")/.."

# 1.31.x pairs with ort 2.0.0-rc.15's `api-31` feature (see Cargo.toml).
ONNXRUNTIME_VERSION="1.31.1"
ONNX_VERSION="1.23.2"
DEST=".tools/onnxruntime"
STAMP="$DEST/VERSION"

pip_install() {
  # A Debian system python refuses plain installs (PEP 668); this machine's tooling python
  # does not. Try the polite way first.
  python3 -m pip install --quiet --disable-pip-version-check "$@" \
    || python3 -m pip install --quiet --disable-pip-version-check --break-system-packages "$@"
}

if [ -f "$DEST/libonnxruntime.so" ] && [ "$(cat "$STAMP" 2>/dev/null)" = "$ONNXRUNTIME_VERSION" ]; then
  echo "setup-onnx: ONNX Runtime $ONNXRUNTIME_VERSION already in $DEST"
else
  workdir="$(mktemp -d)"
  trap 'rm -rf "$workdir"' EXIT
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
    --dest "$workdir" "onnxruntime==$ONNXRUNTIME_VERSION"
  wheel="$(ls "$workdir"/onnxruntime-*.whl)"
  unzip -q -o -j "$wheel" 'onnxruntime/capi/libonnxruntime.so*' -d "$workdir/lib"
  mkdir -p "$DEST"
  # The wheel carries one versioned file (libonnxruntime.so.X.Y.Z); the CPU provider needs
  # nothing else. Install it under the plain name the configuration points at.
  lib="$(ls "$workdir"/lib/libonnxruntime.so* | head -n 1)"
  install -m 0644 "$lib" "$DEST/libonnxruntime.so"
  echo "$ONNXRUNTIME_VERSION" >"$STAMP"
  echo "setup-onnx: installed ONNX Runtime $ONNXRUNTIME_VERSION into $DEST/libonnxruntime.so"
fi

if python3 -c "import onnx, sys; sys.exit(0 if onnx.__version__ == '$ONNX_VERSION' else 1)" 2>/dev/null; then
  echo "setup-onnx: python onnx $ONNX_VERSION already installed"
else
  pip_install "onnx==$ONNX_VERSION"
  echo "setup-onnx: installed python onnx $ONNX_VERSION"
fi
