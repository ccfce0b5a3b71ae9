#!/usr/bin/env bash
# Regenerates the "Baselines (measured)" section of README.md from pedcast's own
# output (between the baselines:begin / baselines:end markers). Needs the data in data/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --quiet
bin="$CARGO_TARGET_DIR/release/pedcast"
section="$(mktemp)"
{
  echo '<!-- baselines:begin (made by scripts/readme-baselines.sh) -->'
  echo 'Made by `pedcast eval --model cv --scene all --r-level 0` and'
  echo '`pedcast eval --model kf --scene all --r-level 5` (loo test splits, one seeded noise'
  echo 'draw per window, the same for every model):'
  echo
  echo '```'
  "$bin" eval --model cv --scene all --r-level 0
  echo '```'
  echo
  echo '```'
  "$bin" eval --model kf --scene all --r-level 5
  echo '```'
  echo
  echo 'The `cv` baseline extrapolates the last *measured* displacement, so at R > 0 it'
  echo 'carries the full sensor noise; `kf` is the filtered alternative. How both move with'
  echo 'the R level (`pedcast eval --model M --scene all --r-level P`, the mean row over the'
  echo 'five scenes; ADE and FDE in m, PICP at 1 sigma, NLL in nats):'
  echo
  echo '| R level | cv ADE | cv FDE | kf ADE | kf FDE | kf PICP pred | kf PICP total | kf NLL | kf MACE |'
  echo '| --- | --- | --- | --- | --- | --- | --- | --- | --- |'
  for r in 0 2 5 10 20; do
    c=$("$bin" eval --model cv --scene all --r-level "$r" | tail -1)
    k=$("$bin" eval --model kf --scene all --r-level "$r" | tail -1)
    echo "$r $c $k" | awk '{printf "| %s %% | %s | %s | %s | %s | %s | %s | %s | %s |\n", $1, $7, $8, $21, $22, $23, $24, $28, $29}'
  done
  echo
  echo 'The process noise q of the filter, fitted by maximum likelihood on each training'
  echo 'split (`pedcast fit-q`):'
  echo
  echo '```'
  "$bin" fit-q
  "$bin" fit-q --scene all-recordings
  echo '```'
  echo '<!-- baselines:end -->'
} > "$section"
python3 - "$section" <<'PY'
import re, sys
section = open(sys.argv[1]).read().rstrip("\n")
text = open("README.md").read()
new = re.sub(r"<!-- baselines:begin.*?<!-- baselines:end -->", lambda m: section, text, flags=re.S)
if new == text and section not in text:
    sys.exit("README.md has no baselines markers")
open("README.md.tmp", "w").write(new)
PY
mv README.md.tmp README.md
rm -f "$section"
echo "README.md: baselines section regenerated"
