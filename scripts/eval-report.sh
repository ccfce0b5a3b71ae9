#!/usr/bin/env bash
# Regenerates the evaluation tables of docs/evaluation.md and docs/models.md (between the eval:begin / eval:end
# markers) from pedcast's own output: the shipped models against kf and cv, per scene,
# on the paper's protocol, by ensemble size, calibration, out of distribution and over
# R levels, and the ablation (scripts/ablation.py); then the figures (`pedcast report`,
# docs/figures/). Needs the data in data/
# (scripts/fetch-data.sh). 83 minutes here, sharing the two cores with other table scripts
# and the test suite; MC dropout's eval commands take most of it (180 components per
# forecast, whose highest-density levels cost most).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
# Each section is made in full before a page is touched.
models="$(python3 scripts/models-table.py)"
evaluation="$(python3 scripts/eval-report.py "$CARGO_TARGET_DIR/release/pedcast")"
ablation="$(python3 scripts/ablation.py "$CARGO_TARGET_DIR/release/pedcast")"
printf '%s\n' "$models" | python3 scripts/readme-section.py models "scripts/models-table.py from data/models/shipped/*.json"
printf '%s\n' "$evaluation" | python3 scripts/readme-section.py eval scripts/eval-report.sh
printf '%s\n' "$ablation" | python3 scripts/readme-section.py ablation scripts/ablation.py
# The figures docs/evaluation.md embeds (docs/figures/*.svg and .png), from the same evaluations.
"$CARGO_TARGET_DIR/release/pedcast" report --out docs/figures
