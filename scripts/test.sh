#!/usr/bin/env bash
# The test command: sets up what the tests need on a fresh machine, then runs them.
#
#   scripts/test.sh [--from DIR] [cargo test args...]
#
# 1. the data (scripts/fetch-data.sh: from a mirror given with --from DIR or
#    PEDCAST_DATA_MIRROR, else downloaded), 2. a venv with the Rerun CLI of the
#    crate's version (PEDCAST_VENV, default ~/.cache/pedcast-venv), 3. the test suite, in the release profile
#    that `cargo run --release` uses too, so nothing builds twice, 4. the Python
#    package built into that venv (`pip install ./python`) and its pytest suite. The cargo target
#    folder lives outside the clone (CARGO_TARGET_DIR, default ~/.cache/pedcast-target)
#    so that later runs build incrementally.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
if [ "${1:-}" = "--from" ]; then
  export PEDCAST_DATA_MIRROR="${2:?--from needs a folder}"
  shift 2
fi
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"

echo "== data"
scripts/fetch-data.sh

echo "== Rerun CLI and SDK (rerun-sdk[datafusion]==0.36.3, for the recording tests)"
venv="${PEDCAST_VENV:-$HOME/.cache/pedcast-venv}"
if ! "$venv/bin/rerun" --version 2>/dev/null | grep -q "0\.36\.3" \
  || ! "$venv/bin/python" -c "import datafusion" 2>/dev/null; then
  python3 -m venv "$venv"
  # datafusion: for reading a recording back as a dataframe (scripts/query-recording.py).
  "$venv/bin/pip" install --quiet "rerun-sdk[datafusion]==0.36.3"
fi
export PEDCAST_RERUN="$venv/bin/rerun"

echo "== tmux (for the terminal app's end-to-end test)"
if ! command -v tmux >/dev/null; then
  if [ "$(id -u)" = 0 ]; then
    apt-get install -y -qq tmux >/dev/null || (apt-get update -qq && apt-get install -y -qq tmux >/dev/null)
  else
    echo "tmux is missing: install it (apt-get install tmux)" >&2
    exit 1
  fi
fi

echo "== layers (no import cycle, and the layer order lib.rs documents)"
python3 scripts/import-cycles.py | tail -n 2

echo "== tests"
cargo test --release --locked "$@"

echo "== Python package (pip install ./python into the test venv, then its pytest suite)"
# The wheel builds in the same cargo target folder and profile, so only the bindings
# themselves compile here.
# rosbags writes the ROS 2 bags the MCAP tests read, mcap reads back what pedcast writes,
# ray runs docs/scale.md's jobs on a local cluster (about 40 s to install).
"$venv/bin/pip" install --quiet pytest rosbags==0.11.9 mcap==1.6.0 ray==2.61.0
"$venv/bin/pip" install --quiet --force-reinstall --no-deps ./python
"$venv/bin/pip" install --quiet numpy
PEDCAST_BIN="$CARGO_TARGET_DIR/release/pedcast" "$venv/bin/python" -m pytest -q python/tests
