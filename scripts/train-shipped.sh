#!/usr/bin/env bash
# Trains the shipped models into data/models/shipped/ (embedded in the binary), and the
# separately trained ensembles of the Table II analogue into data/models/experiments/.
#
#   scripts/train-shipped.sh [ensembles|dropouts|paper|paper-modes|table2|gru|modes|sensing|all]...
#
# Every model is made here exactly as its JSON says (the settings below, the
# reference network: embed 32, hidden 64, M = 3 or p = 0.5):
# - the training recipe chosen by the ablation (scripts/ablation.py): robust noise
#   (matched, clean, weaker or stronger white, AR(1); the filter told the drawn R level),
#   drawn anew each epoch, half the inputs filter means as at test time, and the filter's
#   normalised innovations as an input;
# - loo and all-scene models: at most 40 epochs, patience 6, the learning rate halved
#   after each epoch without a better validation NLL (the budget the kernels' speed
#   bought: it was 20 epochs, patience 4, which the ensembles ran out of); the paper protocols' models: at
#   most 150 epochs, patience 20, a constant learning rate (halving it after each of 20
#   epochs on their small, noisy validation splits froze them); early stopping on up to
#   2000 validation windows;
# - after training, the shrink toward the filter fitted on the validation windows; for
#   the all-scene models (which serve places they never saw) it is then fitted anew
#   leave-one-scene-out (`pedcast tune --cross-fit`: each loo model on its own test
#   scene), which needs the loo models of the same kind first.
# One thread per job (RAYON_NUM_THREADS=1 is fastest for this small net): run two
# instances side by side to use both cores (of the same group or of two: a model one
# instance is training is locked, `NAME.lock/`, and the other goes on to the next). A
# model already there is kept (delete it to retrain).
set -euo pipefail
cd "$(dirname "$0")/.."
groups=("${@:-all}")
# shellcheck source=scripts/pedcast-bin.sh
source scripts/pedcast-bin.sh
out=data/models/shipped
mkdir -p "$out" data/models/experiments
recipe=(--noise robust --redraw --mean-inputs 0.5 --nis-input --val-windows 2000)
common=(--epochs 40 --patience 6 --lr-plateau-factor 0.5 "${recipe[@]}")
# The paper protocols' training splits are small (about 1000 windows): more epochs,
# and more patience for their noisier validation splits.
paper_common=(--epochs 150 --patience 20 "${recipe[@]}")
job() { # path, args...
  local path=$1; shift
  if [[ -f $path.json ]]; then echo "== $path: already there"; return; fi
  if ! mkdir "$path.lock" 2>/dev/null; then echo "== $path: another instance is training it"; return; fi
  echo "== $path: $bin train $* --out $path"
  local t0=$SECONDS
  RAYON_NUM_THREADS=1 "$bin" train "$@" --out "$path" || { rmdir "$path.lock"; return 1; }
  rmdir "$path.lock"
  echo "== $path took $((SECONDS - t0)) s"
}
want() { local g; for g in "${groups[@]}"; do [[ $g == "$1" || $g == all ]] && return 0; done; return 1; }
if want ensembles; then
  # The loo and all-scene ensembles predict K = 20 weighted paths per member (--modes 20,
  # the path-level mixture NLL; --still-mode: mode 0 keeps the observed speed's scale,
  # so that a standing pedestrian keeps a mode that stays put; why 20: docs/models.md,
  # "How many modes"). The all-scene one also trains on starts made from walks
  # (--starts 0.8: eight in ten walking windows made into a pedestrian who stands and
  # then walks), for the VRU `starting` tracks it serves.
  for s in univ eth hotel zara1 zara2; do
    job "$out/loo-$s-ensemble" --model ensemble --scene "$s" --members 3 --modes 20 --still-mode "${common[@]}"
  done
  job "$out/all-ensemble" --model ensemble --scene all --members 3 --modes 20 --still-mode --starts 0.8 "${common[@]}"
  "$bin" tune --model-file "$out/all-ensemble.json" --cross-fit --val-windows 10000
fi
if want dropouts; then
  # Six modes (K = 6; the ensembles have 20, but with B = 30 passes a forecast is
  # already a mixture of 180 components, whose highest-density levels cost most of
  # eval's time), the ensembles' recipe otherwise. The networks of one mode are in the
  # modes group.
  for s in univ eth hotel zara1 zara2; do
    job "$out/loo-$s-dropout" --model dropout --scene "$s" --p 0.5 --modes 6 --still-mode "${common[@]}"
  done
  job "$out/all-dropout" --model dropout --scene all --p 0.5 --modes 6 --still-mode --starts 0.8 "${common[@]}"
  "$bin" tune --model-file "$out/all-dropout.json" --cross-fit --val-windows 10000
fi
if want paper; then
  # Both paper protocols: by pedestrian (paper) and the paper's own random window
  # split (paper-windows); M = 5 as in the paper's Table III, on its five scenes. eth
  # is ETH-hotel pooled. The largest (univ) first, so that two instances end together.
  for s in univ eth hotel zara2 zara1; do
    for p in paper paper-windows; do
      job "$out/$p-$s-ensemble" --model ensemble --scene "$s" --protocol "$p" --members 5 "${paper_common[@]}"
      job "$out/$p-$s-dropout" --model dropout --scene "$s" --protocol "$p" --p 0.5 "${paper_common[@]}"
    done
  done
fi
if want paper-modes; then
  # The paper protocols' ensembles again at K = 6 (--modes 6 --still-mode, the loo ones'
  # choice), in data/models/experiments/: whether the paper's tables keep (or improve)
  # with several modes, beside the shipped one-mode ones (scripts/modes-table.sh).
  for s in univ eth hotel zara2 zara1; do
    for p in paper paper-windows; do
      job "data/models/experiments/$p-$s-k6-ensemble" --model ensemble --scene "$s" --protocol "$p" --members 5 \
        --modes 6 --still-mode "${paper_common[@]}"
    done
  done
fi
if want gru; then
  # The loo ensembles again with a GRU cell (the same recipe and seed as the shipped
  # LSTM ensembles), for the comparison in docs/models.md (scripts/compare-cells.sh).
  for s in univ eth hotel zara1 zara2; do
    job "data/models/experiments/loo-$s-gru-ensemble" --model ensemble --scene "$s" --members 3 --cell gru "${common[@]}"
  done
fi
if want table2; then
  # Table II as the paper did it: an ensemble of each size trained on its own (seed
  # 10 + M); M = 5 is the shipped paper-windows-eth-ensemble.
  for m in 1 2 3 4; do
    job "data/models/experiments/table2-paper-windows-eth-m$m" --model ensemble --scene eth --protocol paper-windows \
      --members "$m" --seed $((10 + m)) "${paper_common[@]}"
  done
fi
if want modes; then
  # The comparisons of scripts/modes-table.sh, in data/models/experiments/, the shipped
  # ensembles' recipe and seed otherwise. First the ensembles and MC dropouts of one
  # mode (K = 1, the paper's network; shipped until the ones of several modes replaced
  # them), and the ensembles of K = 6 (shipped before the K = 20 ones), loo and
  # all-scene, the all-scene ones' shrinks cross-fitted on the loo ones of their kind
  # (put where `tune` looks for loo models of its kind, a data folder of links).
  e=data/models/experiments
  for s in eth hotel zara1 zara2 univ; do
    job "$e/loo-$s-k1-ensemble" --model ensemble --scene "$s" --members 3 "${common[@]}"
  done
  for s in eth hotel zara1 zara2 univ; do
    job "$e/loo-$s-k1-dropout" --model dropout --scene "$s" --p 0.5 "${common[@]}"
  done
  for s in eth hotel zara1 zara2 univ; do
    job "$e/loo-$s-k6-ensemble" --model ensemble --scene "$s" --members 3 --modes 6 --still-mode "${common[@]}"
  done
  # The all-scene ones, each shrink cross-fitted on the loo ones of its kind.
  for kind in k1-ensemble k1-dropout k6-ensemble; do
    all=$e/all-$kind
    [[ $kind == k6-ensemble ]] && all=$e/all-k6-starts80-ensemble
    [[ -z ${MODES_SCENES:-} && ! -f $all.json ]] || continue
    case $kind in
      k1-ensemble) job "$all" --model ensemble --scene all --members 3 "${common[@]}" ;;
      k1-dropout) job "$all" --model dropout --scene all --p 0.5 "${common[@]}" ;;
      k6-ensemble) job "$all" --model ensemble --scene all --members 3 --modes 6 --still-mode --starts 0.8 "${common[@]}" ;;
    esac
    links=$(mktemp -d)
    mkdir "$links/models"
    for d in data/*/; do [[ $d == data/models/ ]] || ln -s "$PWD/$d" "$links/$(basename "$d")"; done
    for s in eth hotel zara1 zara2 univ; do
      for x in json safetensors; do ln -s "$PWD/$e/loo-$s-$kind.$x" "$links/models/loo-$s-${kind#*-}.$x"; done
    done
    PEDCAST_DATA_DIR=$links "$bin" tune --model-file "$all.json" --cross-fit --val-windows 10000
    rm -rf "$links"
  done
  # K side by side on hotel (MODES_K, for instance "3 12"; K = 6 is above, K = 20 shipped).
  for k in ${MODES_K:-}; do
    for s in ${MODES_SCENES:-hotel}; do
      job "$e/loo-$s-k$k-ensemble" --model ensemble --scene "$s" --members 3 --modes "$k" --still-mode "${common[@]}"
    done
  done
  # One network of 20 modes (M = 1), the same recipe: the best of its 20 mode means against
  # the ensembles' pooled modes (scripts/modes-table.sh); the all-scene ones for VRU.
  if [[ -z ${MODES_SCENES:-} ]]; then
    job "$e/all-k20m1-ensemble" --model ensemble --scene all --members 1 --modes 20 --still-mode "${common[@]}"
    job "$e/all-k20m1-starts60-ensemble" --model ensemble --scene all --members 1 --modes 20 --still-mode \
      --starts 0.6 "${common[@]}"
  fi
  for s in ${MODES_SCENES:-eth hotel zara1 zara2 univ}; do
    job "$e/loo-$s-k20m1-ensemble" --model ensemble --scene "$s" --members 1 --modes 20 --still-mode "${common[@]}"
  done
  # Starts made from walks (--starts), for VRU `starting`: the all-scene K = 6 ensemble
  # without them and with fewer of them than the 0.8 of the K = 6 one above (and the shipped one's).
  if [[ -z ${MODES_SCENES:-} ]]; then
    job "$e/all-k6-ensemble" --model ensemble --scene all --members 3 --modes 6 --still-mode "${common[@]}"
    for f in 10 30 60; do
      job "$e/all-k6-starts$f-ensemble" --model ensemble --scene all --members 3 --modes 6 --still-mode \
        --starts "0.$f" "${common[@]}"
    done
    # The K = 6 one with a speed floor of 1.2 m/s (against 0.5): do longer walking modes
    # of a standing pedestrian come of it? (scripts/starting-modes.py)
    job "$e/all-k6-starts80-floor12-ensemble" --model ensemble --scene all --members 3 --modes 6 --still-mode \
      --starts 0.8 --speed-floor 1.2 "${common[@]}"
  fi
fi
if want sensing; then
  # The sensing head of every shipped model checked against the filter's covariance by
  # R level on its validation windows (`pedcast tune --sensing-only`; `train` does it
  # too): the check says where the head serves. Cheap, so it runs over all of them.
  for f in "$out"/*.json; do "$bin" tune --model-file "$f" --sensing-only; done
fi
