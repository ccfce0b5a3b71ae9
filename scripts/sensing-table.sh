#!/usr/bin/env bash
# The predicted sensing covariance against the filter's own, by R level (loo, every
# scene): `sensing_rel_rmse` (RMS difference over the RMS of the filter's covariance)
# and the RMSE in cm^2, for the ensemble and MC dropout. Prints a markdown table; with
# --readme also puts it into docs/evaluation.md (the sensing section).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/pedcast-bin.sh
source scripts/pedcast-bin.sh
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
levels=(0 0.5 1 2 5 10 20 auto)
for m in ensemble dropout; do
  for r in "${levels[@]}"; do
    "$bin" eval --model "$m" --r-level "$r" --format json > "$tmp/$m-$r.json"
  done
done
table=$(python3 - "$tmp" "${levels[@]}" <<'PY'
import json, sys
tmp, levels = sys.argv[1], sys.argv[2:]
scenes = [r["scene"] for r in json.load(open(f"{tmp}/ensemble-{levels[0]}.json"))]
print("| model | R level | served by | " + " | ".join(scenes) + " | worst |")
print("|" + "---|" * (len(scenes) + 4))
fails = []
for m in ["ensemble", "dropout"]:
    for r in levels:
        rows = {x["scene"]: x for x in json.load(open(f"{tmp}/{m}-{r}.json"))}
        rel = [rows[s]["sensing_rel_rmse"] for s in scenes]
        cm2 = [rows[s]["sensing_mse"] ** 0.5 * 1e4 for s in scenes]
        by_filter = [s for s, c in zip(scenes, cm2) if c == 0.0]
        if len(by_filter) == len(scenes):
            served = "filter"
        elif not by_filter:
            served = "head"
        else:
            served = "filter on " + ", ".join(by_filter) + ", head elsewhere"
        cells = " | ".join(f"{a:.2f} ({b:.1f} cm^2)" for a, b in zip(rel, cm2))
        print(f"| {m} | {r} | {served} | {cells} | {max(rel):.2f} |")
        if max(rel) > 0.2:
            fails.append(f"{m} at {r}")
print()
print("Above the target of 0.2: " + (", ".join(fails) if fails else "none") + ".")
# Where each loo model's head serves, from its model file's check (the rule of
# SensingCheckRow::head_range: the longest run of checked levels within the gate).
def head_range(levels, gate):
    best, start = None, None
    for i, (_, rel) in enumerate(levels):
        if rel <= gate:
            start = i if start is None else start
            if best is None or i - start > best[1] - best[0]:
                best = (start, i)
        else:
            start = None
    if best is None:
        return "none"
    lo, hi = levels[best[0]][0], levels[best[1]][0]
    return f"{lo:g} % only" if lo == hi else f"{lo:g} to {hi:g} %"
print()
print("Where the head serves, from each model file's `sensing_check` (told q as a factor of the training q):")
print()
factors = None
rows = []
for m in ["ensemble", "dropout"]:
    for s in scenes:
        c = json.load(open(f"data/models/shipped/loo-{s}-{m}.json"))["sensing_check"]
        factors = [r["q_factor"] for r in c["rows"]]
        rows.append(f"| loo-{s}-{m} | " + " | ".join(head_range(r["levels"], c["gate"]) for r in c["rows"]) + " |")
print("| model | " + " | ".join(f"q x {f:g}" for f in factors) + " |")
print("|" + "---|" * (len(factors) + 1))
print("\n".join(rows))
PY
)
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py sensing scripts/sensing-table.sh
fi
