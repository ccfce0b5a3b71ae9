#!/usr/bin/env bash
# Issue 10's memory check: the peak RSS of one epoch of the shipped recipe (ensemble,
# M = 3, K = 20 modes per member) on two loo training sets of different size (univ: 9,874 training windows,
# zara1: 28,577), one thread; prints a line per set (--readme: also into its docs page, docs/speed.md).
# Needs the data (scripts/fetch-data.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
lines=()
for scene in univ zara1; do
  RAYON_NUM_THREADS=1 /usr/bin/time -f "%e %M" -o "$tmp/time" "$CARGO_TARGET_DIR/release/pedcast" train \
    --model ensemble --scene "$scene" --members 3 --modes 20 --still-mode --epochs 1 --noise robust --redraw \
    --mean-inputs 0.5 --nis-input --no-shrink --out "$tmp/m" > "$tmp/log" 2>&1
  read -r secs kb < "$tmp/time"
  windows="$(sed -n 's/.*: \([0-9]*\) training windows.*/\1/p' "$tmp/log")"
  lines+=("- loo $scene, $windows training windows: peak RSS $((kb / 1024)) MiB, $secs s for the epoch and its validation.")
done
text="$(printf '%s\n' "${lines[@]}")"
echo "$text"
if [[ "${1:-}" == --readme ]]; then
  echo "$text" | python3 scripts/readme-section.py memory scripts/bench-memory.sh
fi
