#!/usr/bin/env bash
# Speed of the networks against the same network in PyTorch, on this machine in one
# run, one thread each (RAYON_NUM_THREADS=1 / torch.set_num_threads(1)):
# training windows per second at batch 64 (M = 1 and M = 3) and inference time per
# window of an M = 3 ensemble at batch 1 and 256. Sets up its own venv with torch
# (PEDCAST_TORCH_VENV, default ~/.cache/pedcast-torch). Prints a markdown table;
# with --readme, also puts it into README.md (the speed section).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/pedcast-target}"
venv="${PEDCAST_TORCH_VENV:-$HOME/.cache/pedcast-torch}"
if ! "$venv/bin/python" -c "import torch" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy
fi
RAYON_NUM_THREADS=1 cargo bench --locked --bench train >/dev/null 2>&1
RAYON_NUM_THREADS=1 cargo bench --locked --bench infer >/dev/null 2>&1
torch_json="$("$venv/bin/python" scripts/torch-reference.py 1)"
table="$(python3 - "$CARGO_TARGET_DIR/criterion" "$torch_json" <<'PY'
import json, sys
root, t = sys.argv[1], json.loads(sys.argv[2])
def ns(path):
    return json.load(open(f"{root}/{path}/new/estimates.json"))["mean"]["point_estimate"]
m1 = 640 / (ns("train_epoch/reference_m1") * 1e-9)
m3 = 640 / (ns("train_epoch/reference_m3") * 1e-9)
b1 = ns("infer_m3/batch1") * 1e-6
b256 = ns("infer_m3/batch256") * 1e-6 / 256
rows = [
    ("training, one network (windows/s)", m1, t["train_windows_per_s_m1"], m1 / t["train_windows_per_s_m1"]),
    ("training, M = 3 ensemble (windows/s)", m3, t["train_windows_per_s_m3"], m3 / t["train_windows_per_s_m3"]),
    ("M = 3 time over one network", m1 / m3, t["train_windows_per_s_m1"] / t["train_windows_per_s_m3"], None),
    ("inference M = 3, batch 1 (ms per window)", b1, t["infer_ms_per_window_m3_b1"], t["infer_ms_per_window_m3_b1"] / b1),
    ("inference M = 3, batch 256 (ms per window)", b256, t["infer_ms_per_window_m3_b256"], t["infer_ms_per_window_m3_b256"] / b256),
]
print(f"| benchmark | pedcast (candle) | PyTorch {t['torch']} | pedcast speed-up |")
print("|---|---|---|---|")
for name, a, b, r in rows:
    fmt = (lambda v: f"{v:,.0f}") if "windows/s" in name else (lambda v: f"{v:.3f}")
    print(f"| {name} | {fmt(a)} | {fmt(b)} | {'-' if r is None else f'{r:.2f}x'} |")
PY
)"
echo "$table"
if [[ "${1:-}" == --readme ]]; then
  echo "$table" | python3 scripts/readme-section.py speed scripts/bench-vs-torch.sh
fi
