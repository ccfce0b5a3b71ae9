#!/usr/bin/env bash
# The docs' pictures of recordings in the stock Rerun web viewer (1280x800, rendered by
# ../shared/tools/rrd-screenshot.sh: headless Chromium, software WebGL):
#   docs/figures/recording.png       zara1 with the ensemble at R = 5 %, the 18 pedestrians
#                                    present at 220 s, on the time timeline at 220 s;
#   docs/figures/recording-turn.png  the turn_left scenario's first window with the
#                                    ensemble, on the horizon timeline at 4.8 s.
# Needs the data (scripts/fetch-data.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
pedcast="$CARGO_TARGET_DIR/release/pedcast"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
# The pedestrians present at frame 5500 (220 s) of zara1's test file.
tracks="$(awk '$1 == 5500.0 { printf "%s%d", sep, $2; sep = "," }' data/eth_ucy/zara1/test/crowds_zara01.txt)"
"$pedcast" log --scene zara1 --model ensemble --r-level 5 --tracks "$tracks" --out "$tmp/zara1.rrd"
RRD_SHOT_TIMELINE=time RRD_SHOT_TIME=220000000000 ../shared/tools/rrd-screenshot.sh "$tmp/zara1.rrd" docs/figures/recording.png
"$pedcast" log --source scenarios --scene turn_left --model ensemble --r-level 5 --windows 0 --out "$tmp/turn.rrd"
RRD_SHOT_TIMELINE=horizon ../shared/tools/rrd-screenshot.sh "$tmp/turn.rrd" docs/figures/recording-turn.png
