#!/usr/bin/env bash
# The LSTM and GRU ensembles side by side (docs/models.md): on each loo scene at R = 5 %,
# the LSTM ensemble of one mode per member (data/models/experiments/loo-SCENE-k1-ensemble,
# the shipped recipe and seed, shipped until the K = 6 ensembles replaced it) against the GRU
# ensemble trained with the same recipe and seed (data/models/experiments/
# loo-SCENE-gru-ensemble, `scripts/train-shipped.sh gru`); then `pedcast bench --cell`
# for each cell, interleaved in rounds (training windows per second, inference times).
#
#   scripts/compare-cells.sh [--readme] [--rounds N]
set -euo pipefail
cd "$(dirname "$0")/.."
readme=0; rounds=3
while [[ $# -gt 0 ]]; do
  case $1 in
    --readme) readme=1 ;;
    --rounds) rounds=$2; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
# shellcheck source=scripts/pedcast-bin.sh
source scripts/pedcast-bin.sh
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
for s in eth hotel univ zara1 zara2; do
  "$bin" eval --model ensemble --scene "$s" --model-file "data/models/experiments/loo-$s-k1-ensemble.json" \
    --format json > "$tmp/lstm-$s.json"
  "$bin" eval --model ensemble --scene "$s" --model-file "data/models/experiments/loo-$s-gru-ensemble.json" \
    --format json > "$tmp/gru-$s.json"
done
for r in $(seq "$rounds"); do
  for c in lstm gru; do "$bin" bench --cell "$c" --format json > "$tmp/bench-$c-$r.json"; done
done
table=$(python3 - "$tmp" "$rounds" <<'PY'
import json, statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
scenes = ["eth", "hotel", "univ", "zara1", "zara2"]
def row(cell, s):
    return json.load(open(f"{tmp}/{cell}-{s}.json"))[0]
def settings(cell, s):
    path = f"data/models/experiments/loo-{s}-k1-ensemble.json" if cell == "lstm" else f"data/models/experiments/loo-{s}-gru-ensemble.json"
    return json.load(open(path))
print("| loo scene | ADE LSTM | ADE GRU | FDE LSTM | FDE GRU | NLL LSTM | NLL GRU | epochs LSTM / GRU |")
print("|---|---|---|---|---|---|---|---|")
mean = {k: {"lstm": [], "gru": []} for k in ["ade", "fde", "nll"]}
for s in scenes:
    l, g = row("lstm", s), row("gru", s)
    for k in mean:
        mean[k]["lstm"].append(l[k]); mean[k]["gru"].append(g[k])
    el, eg = settings("lstm", s)["epochs_run"], settings("gru", s)["epochs_run"]
    print(f"| {s} | {l['ade']:.3f} | {g['ade']:.3f} | {l['fde']:.3f} | {g['fde']:.3f} | {l['nll']:.2f} | {g['nll']:.2f} | {el} / {eg} |")
m = {k: {c: statistics.mean(v) for c, v in d.items()} for k, d in mean.items()}
print(f"| mean | {m['ade']['lstm']:.3f} | {m['ade']['gru']:.3f} | {m['fde']['lstm']:.3f} | {m['fde']['gru']:.3f} | {m['nll']['lstm']:.2f} | {m['nll']['gru']:.2f} | |")
print()
bench = {c: [json.load(open(f"{tmp}/bench-{c}-{r}.json")) for r in range(1, rounds + 1)] for c in ["lstm", "gru"]}
med = lambda c, k: statistics.median(b[k] for b in bench[c])
rel = lambda k: m[k]["gru"] / m[k]["lstm"]
print(f"Over the five held-out scenes the GRU ensembles' mean ADE is {rel('ade'):.3f} times the LSTM ensembles' "
      f"({m['ade']['gru']:.3f} m against {m['ade']['lstm']:.3f} m), their FDE {rel('fde'):.3f} times, their NLL "
      f"{m['nll']['gru'] - m['nll']['lstm']:+.2f} nats"
      + (": the cell makes no difference that matters here." if abs(rel('ade') - 1) < 0.02 and abs(rel('fde') - 1) < 0.02
         and abs(m['nll']['gru'] - m['nll']['lstm']) < 0.05 else "."))
print()
print(f"| `pedcast bench`, one thread, median of {rounds} rounds | LSTM | GRU | GRU / LSTM |")
print("|---|---|---|---|")
for k, unit, d in [("train_windows_per_s_m1", "training, M = 1 (windows/s)", 0), ("train_windows_per_s_m3", "training, M = 3 (windows/s)", 0),
                   ("infer_ms_per_window_m3_b1", "inference, M = 3, batch 1 (ms/window)", 3), ("infer_ms_per_window_m3_b256", "inference, M = 3, batch 256 (ms/window)", 4)]:
    a, b = med("lstm", k), med("gru", k)
    print(f"| {unit} | {a:.{d}f} | {b:.{d}f} | {b / a:.2f} |")
if med("gru", "infer_ms_per_window_m3_b256") > 1.1 * med("lstm", "infer_ms_per_window_m3_b256"):
  print()
  print("The GRU does three quarters of the LSTM's arithmetic, but its candidate gate needs the recurrent "
      "product apart from the input gates (`n = tanh(x_n + r (h W_hn + b_hn))`), a buffer and a pass more "
      "per step that the LSTM's fused step does not have; its batch-256 inference pays for it here.")
PY
)
echo "$table"
if [[ $readme == 1 ]]; then
  echo "$table" | python3 scripts/readme-section.py cells scripts/compare-cells.sh
fi
