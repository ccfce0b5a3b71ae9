#!/usr/bin/env bash
# What a mixture's highest-density levels cost: `pedcast bench --part infer`'s keys
# hdr_ms_per_window_k180 and _reference (one window's levels under a forecast of 180
# components, the packed evaluation against libm's exp one component at a time, the
# same run), and the wall time of `pedcast eval --scene hotel --r-level 5 --calibration
# online` with the shipped ensemble (K = 20) and MC dropout (K = 6), the one-mode ones
# shipped before them (data/models/experiments/loo-hotel-k1-*) and the K = 6 ensemble
# shipped between (loo-hotel-k6-ensemble), one run each.
#
#   scripts/bench-hdr.sh [--readme]     (--readme: also into docs/speed.md, the hdr section)
#
# Needs the data in data/ (scripts/fetch-data.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# shellcheck source=scripts/pedcast-bin.sh
source scripts/pedcast-bin.sh
e=data/models/experiments
keys="$("$bin" bench --part infer --format json | python3 -c '
import json, sys
b = json.load(sys.stdin)
print("%.3f %.3f %.2f" % (b["hdr_ms_per_window_k180"], b["hdr_ms_per_window_k180_reference"], b["hdr_speedup_k180"]))')"
read -r packed reference speedup <<< "$keys"
tmp=$(mktemp); trap 'rm -f "$tmp"' EXIT
seconds() { # eval args...
  local t0 t1
  t0=$(date +%s.%N)
  "$bin" eval --scene hotel --r-level 5 --calibration online "$@" --format json > "$tmp"
  t1=$(date +%s.%N)
  python3 -c "print('%.2f' % ($t1 - $t0))"
}
ens1=$(seconds --model ensemble --model-file "$e/loo-hotel-k1-ensemble.json")
ens6=$(seconds --model ensemble --model-file "$e/loo-hotel-k6-ensemble.json")
ens20=$(seconds --model ensemble)
drop1=$(seconds --model dropout --model-file "$e/loo-hotel-k1-dropout.json")
drop6=$(seconds --model dropout)
windows=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))[0]['windows'])" "$tmp")
cpu="$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
text="On ${cpu:-an unknown CPU}, one thread for the bench keys, two for eval:
- one window's HDR levels (12 steps, 512 draws each) under a forecast of 180 components: ${packed} ms, against ${reference} ms with libm's \`exp\` one component at a time (${speedup} x);
- \`pedcast eval --scene hotel --r-level 5 --calibration online\` (${windows} windows): the ensemble ${ens20} s with 20 modes per member (60 components) against ${ens6} s with six (18) and ${ens1} s with one; MC dropout ${drop6} s with six modes (180 components) against ${drop1} s with one."
echo "$text"
if [[ "${1:-}" == --readme ]]; then
  echo "$text" | python3 scripts/readme-section.py hdr scripts/bench-hdr.sh
fi
