#!/usr/bin/env bash
# Speed of the networks against the same network in PyTorch, on this machine in one
# run, one thread each (`pedcast bench --threads 1` / torch.set_num_threads(1)):
# training windows per second at batch 64 (M = 1 and M = 3) and inference time per
# window of an M = 3 ensemble at batch 1 and 256. Sets up its own venv with torch
# (PEDCAST_TORCH_VENV, default ~/.cache/pedcast-torch). Prints a markdown table;
# with --readme, also puts it into docs/speed.md (the speed section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
venv="${PEDCAST_TORCH_VENV:-$HOME/.cache/pedcast-torch}"
if ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy
fi
cargo build --release --locked --quiet
bin="$CARGO_TARGET_DIR/release/pedcast"
ours1="$("$bin" bench --threads 1 --format json)"
ours2="$("$bin" bench --threads 2 --format json)"
torch_json="$("$venv/bin/python" scripts/torch-reference.py 1)"
table="$(python3 - "$ours1" "$ours2" "$torch_json" <<'PY'
import json, sys
o, o2, t = (json.loads(a) for a in sys.argv[1:4])
m1, m3 = o["train_windows_per_s_m1"], o["train_windows_per_s_m3"]
b1, b256 = o["infer_ms_per_window_m3_b1"], o["infer_ms_per_window_m3_b256"]
rows = [
    ("training, one network (windows/s)", m1, t["train_windows_per_s_m1"], m1 / t["train_windows_per_s_m1"]),
    ("training, M = 3 ensemble (windows/s)", m3, t["train_windows_per_s_m3"], m3 / t["train_windows_per_s_m3"]),
    ("M = 3 time over one network", m1 / m3, t["train_windows_per_s_m1"] / t["train_windows_per_s_m3"], None),
    ("inference M = 3, batch 1 (ms per window)", b1, t["infer_ms_per_window_m3_b1"], t["infer_ms_per_window_m3_b1"] / b1),
    ("inference M = 3, batch 256 (ms per window)", b256, t["infer_ms_per_window_m3_b256"], t["infer_ms_per_window_m3_b256"] / b256),
]
print(f"| benchmark | pedcast | PyTorch {t['torch']} | pedcast speed-up |")
print("|---|---|---|---|")
for name, a, b, r in rows:
    fmt = (lambda v: f"{v:,.0f}") if "windows/s" in name else (lambda v: f"{v:.3f}")
    print(f"| {name} | {fmt(a)} | {fmt(b)} | {'-' if r is None else f'{r:.2f}x'} |")
print()
print(f"Two threads (`pedcast bench --threads 2`) over one: training M = 1 "
      f"{o2['train_windows_per_s_m1'] / m1:.2f}x, M = 3 {o2['train_windows_per_s_m3'] / m3:.2f}x, "
      f"inference batch 256 {b256 / o2['infer_ms_per_window_m3_b256']:.2f}x. "
      f"Training one network runs the matrix products at {o['train_gflops_m1']:.1f} GFLOP/s "
      f"(the whole epoch, sampling included, over the FLOPs of its products).")
PY
)"
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py speed scripts/bench-vs-torch.sh
fi
