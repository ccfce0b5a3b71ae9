#!/usr/bin/env bash
# The README's picture of a recording in the stock Rerun web viewer: logs windows
# 0..30 of eth with the ensemble at R = 5 % and renders the file at 1280x800 with
# ../shared/tools/rrd-screenshot.sh (headless Chromium, software WebGL) into
# docs/figures/recording.png. Needs the data (scripts/fetch-data.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$CARGO_TARGET_DIR/release/pedcast" log --scene eth --model ensemble --r-level 5 --windows 0..30 --out "$tmp/eth.rrd"
../shared/tools/rrd-screenshot.sh "$tmp/eth.rrd" docs/figures/recording.png
