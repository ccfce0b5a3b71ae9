#!/usr/bin/env bash
# The stream's latency (`pedcast bench`'s key stream_p99_ms_50_agents): 50 agents at
# 10 Hz, the M = 3 ensemble, one thread; prints the line (--readme: also into
# docs/speed.md, the stream section). No data needed.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
cargo build --release --locked --quiet
p99="$("$CARGO_TARGET_DIR/release/pedcast" bench --part infer --format json \
  | python3 -c 'import json, sys; print("%.3f" % json.load(sys.stdin)["stream_p99_ms_50_agents"])')"
cpu="$(grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
if grep -q avx512f /proc/cpuinfo; then simd="with AVX-512"; else simd="without AVX-512"; fi
line="On ${cpu:-an unknown CPU} ($simd): \`pedcast stream\`, 50 agents at 10 Hz (their starts spread over 0.4 s), the M = 3 reference ensemble (the network \`pedcast bench\` times), one thread: 99th percentile of the time per input frame ${p99} ms (target: at most 2 ms)."
echo "$line"
if [[ "${1:-}" == --readme ]]; then
  echo "$line" | python3 scripts/readme-section.py stream scripts/bench-stream.sh
fi
