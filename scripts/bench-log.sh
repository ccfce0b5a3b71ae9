#!/usr/bin/env bash
# Issue 4's speed check: log the whole univ test split (24,334 windows) with the
# shipped ensemble at R = 5 %, forecast and recording together; prints the wall time,
# the peak memory (max RSS) and the file size (--readme: also into its docs page, docs/speed.md). Needs
# the data (scripts/fetch-data.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
out="$(mktemp -d)/univ-ensemble.rrd"
/usr/bin/time -f "%e %M" -o "$out.time" "$CARGO_TARGET_DIR/release/pedcast" log --scene univ --model ensemble \
  --r-level 5 --out "$out" >/dev/null
read -r secs kb < "$out.time"
line="univ test split, 24334 windows, ensemble M = 3, R = 5 %: ${secs} s wall, peak memory (max RSS) $((kb / 1024)) MiB, recording $(($(stat -c %s "$out") / 1048576)) MiB."
echo "$line"
if [[ "${1:-}" == --readme ]]; then
  echo "$line" | python3 scripts/readme-section.py logbench scripts/bench-log.sh
fi
rm -rf "$(dirname "$out")"
