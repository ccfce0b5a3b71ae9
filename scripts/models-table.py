#!/usr/bin/env python3
"""Prints the README's table of shipped models (scripts/eval-report.sh puts it between
<!-- models:begin --> and <!-- models:end -->) from their settings JSON in
data/models/shipped/."""
import glob
import json
import os

rows = []
total = 0.0
for path in sorted(glob.glob("data/models/shipped/*.json")):
    s = json.load(open(path))
    t = s["train"]
    name = os.path.basename(path)[:-5]
    kind = t["method"]["kind"]
    size = f"M = {t['net']['members']}" if kind == "ensemble" else f"p = {t['method']['p']}, B = {t['method']['passes']}"
    serves = (f"ETH/UCY {s['scene']} test split ({s['protocol']})" if s["protocol"] in ("loo", "paper")
              else "VRU, scenarios, user CSV")
    total += s["train_seconds"]
    rows.append(f"| `{name}` | {kind} ({size}) | {s['protocol']} | {serves} | {s['train_windows']} | "
                f"{s['epochs_run']} of {t['epochs']} (patience {t['patience']}) | {s['best_val_nll']:.3f} | "
                f"{s['train_seconds'] / 60:.1f} |")
print("\n".join([
    "| model | kind | protocol | serves | training windows | epochs run | best validation NLL | minutes |",
    "|---|---|---|---|---|---|---|---|",
    *rows,
    "",
    f"{len(rows)} models, {total / 60:.0f} minutes of training in all (two at a time, one core each).",
]))
