#!/usr/bin/env bash
# The large-input measurement: a CSV of 1,000 tracks of 1,000 samples (about 25 MB,
# 981,000 windows; scripts/make-big-csv.py) evaluated with kf, kf at --r-level auto,
# the ensemble and the ensemble weighted online with the filter (--combine online);
# prints the wall time and the peak memory (max RSS) of each.
#
#   scripts/bench-big-csv.sh [--readme] [--against BIN]
#
# --against BIN also measures another pedcast binary (an earlier build) the same way,
# in the same run, first; --readme puts the lines into docs/speed.md (bigcsv section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
readme=0 against=""
while [ $# -gt 0 ]; do
  case "$1" in
    --readme) readme=1; shift ;;
    --against) against="${2:?--against needs a pedcast binary}"; shift 2 ;;
    *) echo "usage: $0 [--readme] [--against BIN]" >&2; exit 2 ;;
  esac
done
cargo build --release --locked --quiet
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
python3 scripts/make-big-csv.py "$tmp/big.csv"
measure() { # BIN LABEL
  local line="- $2:"
  for run in "kf" "kf --r-level auto" "ensemble" "ensemble --combine online"; do
    # shellcheck disable=SC2086
    /usr/bin/time -f "%e %M" -o "$tmp/time" "$1" eval --model $run --csv "$tmp/big.csv" >/dev/null 2>&1
    read -r secs kb < "$tmp/time"
    line+=" \`${run}\` ${secs} s, $((kb / 1024)) MiB;"
  done
  echo "${line%;}."
}
text="$(($(stat -c %s "$tmp/big.csv") / 1048576)) MiB CSV, 1000 tracks of 1000 samples, 981000 windows, \`pedcast eval --csv\`, wall time and peak memory (max RSS), one run each on this machine:"$'\n'
if [ -n "$against" ]; then
  text+="$(measure "$against" "the earlier build $(basename "$against")")"$'\n'
fi
text+="$(measure "$CARGO_TARGET_DIR/release/pedcast" "this build")"
echo "$text"
if [ "$readme" = 1 ]; then
  echo "$text" | python3 scripts/readme-section.py bigcsv scripts/bench-big-csv.sh
fi
