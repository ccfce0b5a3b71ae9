#!/usr/bin/env bash
# Longer fuzz runs of every parser than CI's 100,000 inputs each (tests/fuzz.rs):
#   scripts/fuzz.sh [INPUTS_PER_PARSER [SEED]]   (default 10,000,000; SEED 0 starts
#   with CI's inputs, another SEED draws others)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
PEDCAST_FUZZ_CASES="${1:-10000000}" PEDCAST_FUZZ_SEED="${2:-0}" cargo test --release --locked --test fuzz -- --nocapture
