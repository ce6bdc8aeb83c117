#!/usr/bin/env bash
# The engine's case matrix: synthetic clips of each class the engine must get right or call
# ambiguous (k-blade fans, thin and translucent blades, housings and grilles, spoked wheels,
# heavy blur, rolling shutter, 240 fps propellers, a slow card at 1080p), one line each:
# status, answer, error against the exact truth over the measured window, the truth's rank
# among the candidates and the verdict (a WRONG-OK is an `ok` more than 2 % off).
#
#   scripts/case-matrix/run.sh [SPINRATE_BINARY] [-- ESTIMATE_OPTIONS...]
#
# Clips are cached in target/case-matrix (synthesis takes a few minutes the first time).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
binary=${1:-$root/target/release/spinrate}
shift || true
[ "${1:-}" = "--" ] && shift
clips=$root/target/case-matrix
mkdir -p "$clips"
while IFS='|' read -r name args; do
  [ -z "$name" ] && continue
  if [ ! -f "$clips/$name.mp4" ]; then
    size=(--size 640x480)
    [[ $args == *--size* ]] && size=()
    # shellcheck disable=SC2086
    "$binary" synth "$clips/$name.mp4" "${size[@]}" $args > "$clips/$name.truth.json"
  fi
done < "$root/scripts/case-matrix/specs.txt"
python3 "$root/scripts/case-matrix/report.py" "$binary" "$clips" "$@"
