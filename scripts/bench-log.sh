#!/usr/bin/env bash
# The logging benchmark: log the whole univ test split (24,334 windows) with the
# shipped ensemble at R = 5 %, forecast and recording together; prints the wall time,
# the peak memory (max RSS) and the file size. Needs the data (scripts/fetch-data.sh).
#
#   scripts/bench-log.sh [--readme] [--against BIN] [--also-model FILE]
#
# --against BIN also times another pedcast binary (an earlier build) the same way, in
# the same run, first; --also-model FILE also times this build with another model file
# (`--model-file`, for instance the one-mode ensemble of data/models/experiments/);
# --readme puts the lines into the docs (docs/speed.md, docs/recordings.md: the
# logbench section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
readme=0 against="" also=""
while [ $# -gt 0 ]; do
  case "$1" in
    --readme) readme=1; shift ;;
    --against) against="${2:?--against needs a pedcast binary}"; shift 2 ;;
    --also-model) also="${2:?--also-model needs a model file}"; shift 2 ;;
    *) echo "usage: $0 [--readme] [--against BIN] [--also-model FILE]" >&2; exit 2 ;;
  esac
done
cargo build --release --locked --quiet
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
measure() { # BIN LABEL [log args...]
  local bin=$1 label=$2; shift 2
  /usr/bin/time -f "%e %M" -o "$tmp/time" "$bin" log --scene univ --model ensemble --r-level 5 "$@" --out "$tmp/univ.rrd" >/dev/null
  read -r secs kb < "$tmp/time"
  echo "- $label: ${secs} s wall, peak memory (max RSS) $((kb / 1024)) MiB, recording $(($(stat -c %s "$tmp/univ.rrd") / 1048576)) MiB."
  rm -f "$tmp/univ.rrd"
}
text="univ test split, 24334 windows, ensemble M = 3, R = 5 %, one run each on this machine:"$'\n'
if [ -n "$against" ]; then
  text+="$(measure "$against" "the earlier build $(basename "$against")")"$'\n'
fi
if [ -n "$also" ]; then
  text+="$(measure "$CARGO_TARGET_DIR/release/pedcast" "this build with $also" --model-file "$also")"$'\n'
fi
text+="$(measure "$CARGO_TARGET_DIR/release/pedcast" "this build")"
echo "$text"
if [ "$readme" = 1 ]; then
  echo "$text" | python3 scripts/readme-section.py logbench scripts/bench-log.sh
fi
