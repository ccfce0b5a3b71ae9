#!/usr/bin/env bash
# The filter and the network weighted online (`pedcast eval --combine online`) beside
# each alone, at R = 5 %: ADE as a ratio to the filter's on every loo scene and VRU
# behaviour, for the default learning rate and others (its sensitivity). Prints a
# markdown table; with --readme also puts it into docs/evaluation.md (the combine section).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/pedcast-bin.sh
source scripts/pedcast-bin.sh
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
etas=(0.01 0.03 0.1 0.3)
# name, then the eval arguments of the source.
configs=("eth_ucy --source eth_ucy" "vru --source vru" "clean --source scenarios --sim-r-level 0")
for c in "${configs[@]}"; do
  read -r src args <<< "$c"
  # shellcheck disable=SC2086
  "$bin" eval --model kf $args --format json > "$tmp/$src-kf.json"
  # shellcheck disable=SC2086
  "$bin" eval --model ensemble $args --format json > "$tmp/$src-ensemble.json"
  for eta in "${etas[@]}"; do
    # shellcheck disable=SC2086
    "$bin" eval --model ensemble $args --combine online --combine-eta "$eta" --format json > "$tmp/$src-c$eta.json"
  done
done
table=$(python3 - "$tmp" "${etas[@]}" <<'PY'
import json, statistics, sys
tmp, etas = sys.argv[1], sys.argv[2:]
default = "0.1"
def rows(src, what):
    return {r["scene"]: r for r in json.load(open(f"{tmp}/{src}-{what}.json"))}
head = "| source | scene | kf ADE (m) | ensemble / kf | ensemble+kf / kf (eta " + default + ") | " + " | ".join(f"eta {e}" for e in etas if e != default) + " |"
print(head)
print("|" + "---|" * (head.count("|") - 1))
summary = {}
for src, name in [("eth_ucy", "ETH/UCY (loo)"), ("vru", "VRU"), ("clean", "scenarios, clean, told 5 %")]:
    kf, ens = rows(src, "kf"), rows(src, "ensemble")
    comb = {e: rows(src, f"c{e}") for e in etas}
    for s in kf:
        r = lambda d: d[s]["ade"] / kf[s]["ade"]
        others = " | ".join(f"{r(comb[e]):.3f}" for e in etas if e != default)
        print(f"| {name} | {s} | {kf[s]['ade']:.3f} | {r(ens):.3f} | {r(comb[default]):.3f} | {others} |")
    summary[src] = (
        statistics.mean(ens[s]["ade"] / kf[s]["ade"] for s in kf),
        statistics.mean(comb[default][s]["ade"] / kf[s]["ade"] for s in kf),
        max(comb[default][s]["ade"] / kf[s]["ade"] for s in kf),
        max(ens[s]["ade"] / kf[s]["ade"] for s in kf),
    )
print()
(le, lc, _, _), (ve, vc, vmax, vemax), (se, sc, smax, semax) = summary["eth_ucy"], summary["vru"], summary["clean"]
print(f"Over the loo scenes the mean ADE ratio to the filter is {le:.3f} for the ensemble and {lc:.3f} combined; "
      f"on VRU the worst behaviour goes from {vemax:.3f} (ensemble) to {vmax:.3f} (combined); on the clean "
      f"scenarios the worst from {semax:.3f} to {smax:.3f}.")
PY
)
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py combine scripts/combine-table.sh
fi
