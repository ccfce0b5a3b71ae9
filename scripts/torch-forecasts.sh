#!/usr/bin/env bash
# A model from outside pedcast, analysed by pedcast: scripts/export-torch-forecasts.py
# trains the small PyTorch reference network on each loo split (a few epochs, one
# thread, seeded) and writes its test forecasts as a forecasts file; `pedcast eval
# --forecasts` scores them beside the shipped ensemble, MC dropout and kf on the same
# windows, at R = 5 % (the level the files' inputs were measured at).
#
#   scripts/torch-forecasts.sh [--docs] [--epochs N] [SCENE ...]   (default: every loo scene)
#
# Sets up its own venv with torch and the pedcast package (PEDCAST_TORCH_VENV, default
# ~/.cache/pedcast-torch); keeps the files in recordings/torch-forecasts/ (NAME.jsonl,
# for `pedcast tui --forecasts` and `pedcast log --forecasts`). Prints a markdown table;
# with --docs, also puts it into docs/evaluation.md (the torch-forecasts section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
docs=false
epochs=5
scenes=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --docs) docs=true ;;
    --epochs) epochs="${2:?--epochs needs a number}"; shift ;;
    *) scenes+=("$1") ;;
  esac
  shift
done
[[ ${#scenes[@]} -gt 0 ]] || scenes=(eth hotel univ zara1 zara2)
source scripts/pedcast-bin.sh
venv="${PEDCAST_TORCH_VENV:-$HOME/.cache/pedcast-torch}"
if ! "$venv/bin/python" -c "import torch, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy
fi
"$venv/bin/pip" install --quiet --force-reinstall --no-deps ./python
out=recordings/torch-forecasts
mkdir -p "$out"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
for s in "${scenes[@]}"; do
  echo "== $s" >&2
  "$venv/bin/python" scripts/export-torch-forecasts.py "$s" "$out/loo-$s-torch.jsonl" --epochs "$epochs" >&2
  for m in ensemble dropout kf; do
    "$bin" eval --model "$m" --scene "$s" --forecasts "$out/loo-$s-torch.jsonl" --calibration online \
      --format json > "$tmp/$m-$s.json"
  done
done
table=$(python3 - "$tmp" "$epochs" "${scenes[@]}" <<'PY'
import json, sys
tmp, epochs, scenes = sys.argv[1], sys.argv[2], sys.argv[3:]
f3 = lambda v: "-" if v is None else f"{v:.3f}"
cols = [("ade", "ADE"), ("fde", "FDE"), ("min_ade", "minADE20"), ("min_fde", "minFDE20"), ("nll", "NLL"),
        ("picp_total", "PICP total"), ("mace", "MACE"), ("mace_online", "MACE online"),
        ("sigma_error_spearman", "sigma-error rank corr.")]
print(f"The PyTorch reference network ({epochs} epochs per loo split, its forecasts read with `--forecasts`) beside")
print("pedcast's shipped models on the same loo test windows, R = 5 %; the file's sampled paths are its own (20")
print("per window), the others' drawn by pedcast:")
print()
print("| scene | model | windows | " + " | ".join(c[1] for c in cols) + " |")
print("|---|---|---|" + "---|" * len(cols))
sums = {}
for s in scenes:
    rows = {}
    for m in ["ensemble", "dropout", "kf"]:
        r = json.load(open(f"{tmp}/{m}-{s}.json"))
        rows[m] = r[0]
        rows["torch"] = r[1]  # the file's row, the same in each
    for m, label in [("torch", "torch reference (file)"), ("ensemble", "ensemble (shipped)"),
                     ("dropout", "dropout (shipped)"), ("kf", "kf")]:
        r = rows[m]
        print(f"| {s} | {label} | {r['windows']} | " + " | ".join(f3(r.get(k)) for k, _ in cols) + " |")
        for k, _ in cols:
            sums.setdefault((m, k), []).append(r.get(k))
if len(scenes) > 1:
    for m, label in [("torch", "torch reference (file)"), ("ensemble", "ensemble (shipped)"),
                     ("dropout", "dropout (shipped)"), ("kf", "kf")]:
        cells = []
        for k, _ in cols:
            v = sums[(m, k)]
            cells.append("-" if any(x is None for x in v) else f"{sum(v) / len(v):.3f}")
        print(f"| mean | {label} | | " + " | ".join(cells) + " |")
PY
)
echo "$table"
if $docs; then
  echo "$table" | python3 scripts/readme-section.py torch-forecasts "scripts/torch-forecasts.sh --docs"
fi
