#!/usr/bin/env bash
# K = 1 (the shipped loo ensembles) against networks of several modes
# (data/models/experiments/loo-SCENE-kK-ensemble, made by `scripts/train-shipped.sh
# modes`) and kf, on the loo test windows of each scene: the mean ADE / FDE, the best
# of 20 sampled paths (min_ade / min_fde) and of the mode means (min_*_modes), the miss
# rate, brier-minFDE, the NLLs (moment Gaussian, mixture, KDE of the paths), PICP and
# MACE, and online MACE. One JSON line per (model, scene, R level) on stdout.
#
#   scripts/compare-modes.sh [K ...]     (default: 3 6; R levels: R_LEVELS, default "0 5")
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/pedcast-bin.sh
ks=("${@:-3 6}")
read -r -a ks <<< "${ks[*]}"
keys='{model, scene, r_level, windows, ade, fde, min_ade, min_fde, min_ade_modes, min_fde_modes, miss_rate, brier_min_fde, nll, nll_mixture, nll_kde, picp_pred, picp_total, mace, mace_online}'
row() { # label, eval args...
  local label=$1; shift
  "$bin" eval "$@" --calibration online --format json | python3 -c "
import json, sys
for r in json.load(sys.stdin):
    keep = {k: r.get(k) for k in '$keys'.strip('{}').replace(' ', '').split(',')}
    keep['model'] = '$label'
    print(json.dumps(keep))"
}
for r in ${R_LEVELS:-0 5}; do
  for s in eth hotel univ zara1 zara2; do
    row kf --model kf --scene "$s" --r-level "$r"
    row k1 --model ensemble --scene "$s" --r-level "$r"
    for k in "${ks[@]}"; do
      f="data/models/experiments/loo-$s-k$k-ensemble.json"
      if [[ -f $f ]]; then row "k$k" --model ensemble --model-file "$f" --scene "$s" --r-level "$r"; fi
    done
  done
done
