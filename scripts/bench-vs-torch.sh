#!/usr/bin/env bash
# Speed of the networks against the same network in PyTorch, on this machine, one
# thread each (`pedcast bench --threads 1` / torch.set_num_threads(1)): training
# windows per second at batch 64 (M = 1 and M = 3) and inference time per window of an
# M = 3 ensemble at batch 1 and 256; and pedcast on two threads over one.
#
#   scripts/bench-vs-torch.sh [--readme] [--rounds N]
#
# The machine's speed drifts by more than the ratios measured, so the two run
# interleaved in rounds (pedcast on one thread, PyTorch, pedcast on two threads; again,
# N rounds, default 5): each round gives its own ratios, and the table has their median
# with the range over the rounds. Sets up its own venv with torch (PEDCAST_TORCH_VENV,
# default ~/.cache/pedcast-torch). Prints a markdown table; with --readme, also puts it
# into docs/speed.md (the speed section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
readme=false
rounds=5
while [[ $# -gt 0 ]]; do
  case "$1" in
    --readme) readme=true ;;
    --rounds) rounds="${2:?--rounds needs a number}"; shift ;;
    *) echo "usage: scripts/bench-vs-torch.sh [--readme] [--rounds N]" >&2; exit 2 ;;
  esac
  shift
done
venv="${PEDCAST_TORCH_VENV:-$HOME/.cache/pedcast-torch}"
if ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy
fi
cargo build --release --locked --quiet
bin="$CARGO_TARGET_DIR/release/pedcast"
runs="$(mktemp)"
trap 'rm -f "$runs"' EXIT
one_line() { python3 -c 'import json, sys; print(json.dumps(json.load(sys.stdin)))'; }
for ((r = 1; r <= rounds; r++)); do
  echo "round $r of $rounds" >&2
  {
    printf '{"ours1": %s, ' "$("$bin" bench --threads 1 --format json | one_line)"
    printf '"torch": %s, ' "$("$venv/bin/python" scripts/torch-reference.py 1 | one_line)"
    printf '"ours2": %s}\n' "$("$bin" bench --threads 2 --format json | one_line)"
  } >>"$runs"
done
table="$(python3 - "$runs" <<'PY'
import json, os, statistics, sys
rounds = [json.loads(line) for line in open(sys.argv[1])]
cpu = open("/proc/cpuinfo").read()
model = next((l.split(":", 1)[1].strip() for l in cpu.splitlines() if l.startswith("model name")), "unknown CPU")
avx512 = "with AVX-512 (pedcast's own microkernel)" if "avx512f" in cpu else "without AVX-512 (the gemm crate's kernels)"
print(f"On {model}, {os.cpu_count()} cores, {avx512}:")
print()
def of(get):
    """The median over the rounds, and the range."""
    v = sorted(get(r) for r in rounds)
    return statistics.median(v), v[0], v[-1]
def ratio(get):
    m, lo, hi = of(get)
    return f"{m:.2f}x ({lo:.2f} to {hi:.2f})"
def value(get, windows):
    m, lo, hi = of(get)
    f = (lambda v: f"{v:,.0f}") if windows else (lambda v: f"{v:.3f}")
    return f"{f(m)} ({f(lo)} to {f(hi)})"
rows = [
    ("training, one network (windows/s)", "train_windows_per_s_m1", True),
    ("training, M = 3 ensemble (windows/s)", "train_windows_per_s_m3", True),
    ("inference M = 3, batch 1 (ms per window)", "infer_ms_per_window_m3_b1", False),
    ("inference M = 3, batch 256 (ms per window)", "infer_ms_per_window_m3_b256", False),
]
t = rounds[0]["torch"]["torch"]
print(f"| benchmark | pedcast | PyTorch {t} | pedcast speed-up |")
print("|---|---|---|---|")
for name, key, windows in rows:
    ours, theirs = (lambda r: r["ours1"][key]), (lambda r: r["torch"][key])
    speedup = (lambda r: ours(r) / theirs(r)) if windows else (lambda r: theirs(r) / ours(r))
    print(f"| {name} | {value(ours, windows)} | {value(theirs, windows)} | {ratio(speedup)} |")
m3 = lambda side: lambda r: r[side]["train_windows_per_s_m1"] / r[side]["train_windows_per_s_m3"]
print(f"| M = 3 time over one network | {of(m3('ours1'))[0]:.2f} | {of(m3('torch'))[0]:.2f} | - |")
print()
two = lambda key, faster: lambda r: (r["ours2"][key] / r["ours1"][key]) if faster else (r["ours1"][key] / r["ours2"][key])
print(f"Medians over {len(rounds)} interleaved rounds, the range in brackets. Two threads "
      f"(`pedcast bench --threads 2`) over one: training M = 1 {ratio(two('train_windows_per_s_m1', True))}, "
      f"M = 3 {ratio(two('train_windows_per_s_m3', True))}, inference batch 256 "
      f"{ratio(two('infer_ms_per_window_m3_b256', False))}. Training one network runs the matrix "
      f"products at {of(lambda r: r['ours1']['train_gflops_m1'])[0]:.1f} GFLOP/s (the whole epoch, "
      f"sampling included, over the FLOPs of its products).")
PY
)"
echo "$table"
if $readme; then
  echo "$table" | python3 scripts/readme-section.py speed scripts/bench-vs-torch.sh
fi
