#!/usr/bin/env bash
# Where the time of training and of batch inference goes, on one thread: `perf record`
# over `pedcast bench --threads 1 --part train` and `--part infer`, the samples grouped
# by what the functions do. Needs `perf` (linux-perf). Prints a markdown table; with
# --readme, also puts it into docs/speed.md (the profile section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
command -v perf >/dev/null || { echo "profile.sh: perf is not installed (apt install linux-perf)" >&2; exit 1; }
cargo build --release --locked --quiet
bin="$CARGO_TARGET_DIR/release/pedcast"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for part in train infer; do
  perf record -q -o "$tmp/$part.data" -- "$bin" bench --threads 1 --part "$part" --format json >/dev/null 2>&1
  perf report -i "$tmp/$part.data" --no-children --sort symbol --stdio -q 2>/dev/null > "$tmp/$part.txt"
done
table="$(python3 - "$tmp/train.txt" "$tmp/infer.txt" <<'PY'
import re, sys
groups = [
    ("matrix products (AVX-512 microkernel, or the gemm crate)", ("gemm512", "gemm_")),
    ("LSTM gates and cell (`activations.rs`)", ("activations",)),
    ("loss, masks, sums, transposes (`kernels.rs`)", ("model::kernels",)),
    ("training examples: filter, CTS sampling, features", ("filter::", "features::", "rand", "chacha", "sampling")),
    ("inputs, mixture moments, forecasts", ("forecaster", "uncertainty", "forecast::", "mixture")),
    ("memory copies and allocation", ("memmove", "memset", "memcpy", "mi_", "_mi_", "alloc")),
]
def shares(path):
    out = {name: 0.0 for name, _ in groups}
    out["other"] = 0.0
    for line in open(path):
        m = re.match(r"\s*([\d.]+)%\s+\[\.\]\s+(.*)", line)
        if not m:
            continue
        pct, sym = float(m.group(1)), m.group(2)
        for name, keys in groups:
            if any(k in sym for k in keys):
                out[name] += pct
                break
        else:
            out["other"] += pct
    return out
train, infer = shares(sys.argv[1]), shares(sys.argv[2])
print("| share of the samples | training (M = 1 and 3) | inference (M = 3, batch 1 and 256) |")
print("|---|---|---|")
for name in [n for n, _ in groups] + ["other"]:
    print(f"| {name} | {train[name]:.0f} % | {infer[name]:.0f} % |")
PY
)"
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py profile scripts/profile.sh
fi
