#!/usr/bin/env bash
# The test command: sets up what the tests need on a fresh machine, then runs them.
#
#   scripts/test.sh [--from DIR] [cargo test args...]
#
# 1. the data (scripts/fetch-data.sh: from a mirror given with --from DIR or
#    PEDCAST_DATA_MIRROR, else downloaded), 2. the test suite, in the release profile
#    that `cargo run --release` uses too, so nothing builds twice. The cargo target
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

echo "== tests"
cargo test --release --locked "$@"
