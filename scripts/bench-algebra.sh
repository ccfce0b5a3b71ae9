#!/usr/bin/env bash
# Why the 2x2 algebra is hand-written (uncertainty::Cov2) and not nalgebra: times the
# per-step operations both ways on the same random covariances (benches/algebra.rs)
# and prints a table (--readme: also into its docs page, docs/speed.md). No data needed.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
table="$(cargo bench --locked --quiet --bench algebra 2>/dev/null | grep '^|')"
cpu="$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo | head -1)"
text="$(printf '%s\n\nOne thread on %s, 16,384 covariances, median of 21 runs, %s.\n' "$table" "$cpu" "$(date -u +%Y-%m-%d)")"
echo "$text"
if [[ "${1:-}" == --readme ]]; then
  echo "$text" | python3 scripts/readme-section.py algebra scripts/bench-algebra.sh
fi
