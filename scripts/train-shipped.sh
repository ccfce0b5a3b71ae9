#!/usr/bin/env bash
# Trains the shipped models into data/models/shipped/ (embedded in the binary).
#
#   scripts/train-shipped.sh [ensembles|dropouts|paper|all]
#
# Settings: the reference network (embed 32, hidden 64), M = 3 or p = 0.5, at most
# 12 epochs with patience 3 (SPEC allows early stopping; 150 epochs of 30k windows
# do not fit a working session on 2 cores: one epoch of an M = 3 ensemble on 30k
# windows takes about 30 s here), early stopping on up to 2000 validation windows.
# One thread per job (RAYON_NUM_THREADS=1 is fastest for this small net): run two
# groups side by side to use both cores. A model already in data/models/shipped/ is
# kept (delete it to retrain).
set -euo pipefail
cd "$(dirname "$0")/.."
group=${1:-all}
bin=${PEDCAST_BIN:-}
if [[ -z "$bin" ]]; then
  cargo build --release --locked
  bin="${CARGO_TARGET_DIR:-target}/release/pedcast"
fi
out=data/models/shipped
mkdir -p "$out"
common=(--epochs 12 --patience 3 --val-windows 2000)
# The paper protocol's training splits are small (288 windows for eth, 822 for hotel):
# more epochs, and more patience for the noisier validation split.
paper_common=(--epochs 150 --patience 20 --val-windows 2000)
job() { # name, args...
  local name=$1; shift
  if [[ -f $out/$name.json ]]; then echo "== $name: already there"; return; fi
  echo "== $name: $bin train ${common[*]} $* --out $out/$name"
  local t0=$SECONDS
  RAYON_NUM_THREADS=1 "$bin" train "${common[@]}" "$@" --out "$out/$name"
  echo "== $name took $((SECONDS - t0)) s"
}
if [[ $group == ensembles || $group == all ]]; then
  for s in univ eth hotel zara1 zara2; do job "loo-$s-ensemble" --model ensemble --scene "$s" --members 3; done
  job all-ensemble --model ensemble --scene all --members 3
fi
if [[ $group == dropouts || $group == all ]]; then
  for s in univ eth hotel zara1 zara2; do job "loo-$s-dropout" --model dropout --scene "$s" --p 0.5; done
  job all-dropout --model dropout --scene all --p 0.5
fi
if [[ $group == paper || $group == all ]]; then
  for s in eth hotel; do
    # M = 5 on the paper protocol: the Table II analogue uses members 1..M of it.
    job "paper-$s-ensemble" --model ensemble --scene "$s" --protocol paper --members 5 "${paper_common[@]}"
    job "paper-$s-dropout" --model dropout --scene "$s" --protocol paper --p 0.5 "${paper_common[@]}"
  done
fi
