#!/usr/bin/env bash
# What each kind of uncertainty is worth, for the shipped ensemble, MC dropout and kf on
# each loo scene at R = 5 %:
# 1. each kind's share of the total variance (trace) at 1.2 and 4.8 s (`share_*`), and
#    the rank correlation over windows between the predictive sigma and the error at
#    4.8 s (`sigma_error_spearman`);
# 2. how well each window's epistemic and total variance at 4.8 s tell other windows
#    from the scene's own (`eval --ood-against`, AUROC; 0.5 is chance, above 0.5 the
#    other windows score higher): the VRU tracks (every behaviour), the built-in fast
#    walkers and turns (scenarios walk_fast, turn_left, turn_right), and runners at
#    4 m/s (straight tracks made here as a CSV: 40 runners, 12 s each, seeded).
#
#   scripts/uncertainty-worth.sh [--docs]
#
# Prints markdown; with --docs, also puts it into docs/evaluation.md (the
# uncertainty-worth section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
docs=false
[[ ${1:-} == --docs ]] && docs=true
source scripts/pedcast-bin.sh
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
python3 - "$tmp/runners.csv" <<'PY'
import math, random, sys
rng = random.Random(7)
with open(sys.argv[1], "w") as f:
    f.write("id,t,x,y\n")
    for i in range(40):
        speed = 4.0 * (1 + 0.08 * rng.gauss(0, 1))
        heading = rng.uniform(0, 2 * math.pi)
        x0, y0 = rng.uniform(-5, 5), rng.uniform(-5, 5)
        for k in range(31):
            t = 0.4 * k
            f.write(f"r{i},{t:.1f},{x0 + speed * t * math.cos(heading):.4f},{y0 + speed * t * math.sin(heading):.4f}\n")
PY
for m in ensemble dropout kf; do
  "$bin" eval --model "$m" --scene all --ood-against vru --samples 0 --format json > "$tmp/$m-vru.json"
  "$bin" eval --model "$m" --scene all --ood-against scenarios:walk_fast,turn_left,turn_right --samples 0 \
    --format json > "$tmp/$m-scen.json"
  "$bin" eval --model "$m" --scene all --ood-against "$tmp/runners.csv" --samples 0 --format json > "$tmp/$m-run.json"
done
table=$(python3 - "$tmp" <<'PY'
import json, sys
tmp = sys.argv[1]
f3 = lambda v: "-" if v is None else f"{v:.3f}"
pct = lambda v: "-" if v is None else f"{100 * v:.2f} %"
models = [("ensemble", "ensemble (M = 3)"), ("dropout", "dropout (p = 0.5, 30 passes)"), ("kf", "kf")]
rows = {(m, s): {r["scene"]: r for r in json.load(open(f"{tmp}/{m}-{s}.json"))} for m, _ in models for s in ["vru", "scen", "run"]}
scenes = list(rows[("ensemble", "vru")].keys())
print("Shares of the total variance (trace of aleatoric, epistemic and sensing) at 1.2 s and 4.8 s, and the")
print("rank correlation over windows between the predictive sigma and the error at 4.8 s; loo test windows, R = 5 %:")
print()
print("| scene | model | aleatoric 1.2 / 4.8 s | epistemic 1.2 / 4.8 s | sensing 1.2 / 4.8 s | sigma-error rank corr. |")
print("|---|---|---|---|---|---|")
for s in scenes:
    for m, label in models:
        r = rows[(m, "vru")][s]
        sh = lambda k: "-" if r[k] is None else f"{pct(r[k][0])} / {pct(r[k][3])}"
        print(f"| {s} | {label} | {sh('share_aleatoric')} | {sh('share_epistemic')} | {sh('share_sensing')} | {f3(r['sigma_error_spearman'])} |")
print()
print("How well each window's variance at 4.8 s tells other windows (scored higher) from the scene's own, as the")
print("area under the ROC curve (0.5: chance; below 0.5 the other windows score lower): epistemic / total variance.")
n = {k: rows[("ensemble", k)][scenes[0]]["ood_windows"] for k in ["vru", "scen", "run"]}
print(f"VRU: every behaviour ({n['vru']} windows); fast walkers and turns: scenarios walk_fast, turn_left, turn_right")
print(f"({n['scen']} windows); runners: 40 straight tracks at 4 m/s ({n['run']} windows):")
print()
print("| scene | model | VRU | fast walkers and turns | runners at 4 m/s |")
print("|---|---|---|---|---|")
for s in scenes:
    for m, label in models:
        cell = lambda k: f"{f3(rows[(m, k)][s]['epistemic_auroc'])} / {f3(rows[(m, k)][s]['total_auroc'])}"
        print(f"| {s} | {label} | {cell('vru')} | {cell('scen')} | {cell('run')} |")
PY
)
echo "$table"
if $docs; then
  echo "$table" | python3 scripts/readme-section.py uncertainty-worth "scripts/uncertainty-worth.sh --docs"
fi
