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
        served = "filter" if max(cm2) == 0.0 else ("head" if r != "auto" else "head (estimate in 2-20 %)")
        cells = " | ".join(f"{a:.2f} ({b:.1f} cm^2)" for a, b in zip(rel, cm2))
        print(f"| {m} | {r} | {served} | {cells} | {max(rel):.2f} |")
        if max(rel) > 0.2:
            fails.append(f"{m} at {r}")
print()
print("Above the target of 0.2: " + (", ".join(fails) if fails else "none") + ".")
PY
)
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py sensing scripts/sensing-table.sh
fi
