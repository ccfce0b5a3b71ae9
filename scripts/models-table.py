#!/usr/bin/env python3
"""Writes the README's table of shipped models (between <!-- models:begin --> and
<!-- models:end -->) from their settings JSON in data/models/shipped/."""
import glob
import json
import os
import re
import sys

readme = sys.argv[1] if len(sys.argv) > 1 else "README.md"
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
table = "\n".join([
    "<!-- models:begin (made by scripts/models-table.py from data/models/shipped/*.json) -->",
    "| model | kind | protocol | serves | training windows | epochs run | best validation NLL | minutes |",
    "|---|---|---|---|---|---|---|---|",
    *rows,
    "",
    f"{len(rows)} models, {total / 60:.0f} minutes of training in all (two at a time, one core each).",
    "<!-- models:end -->",
])
text = open(readme).read()
text = re.sub(r"<!-- models:begin.*?<!-- models:end -->", lambda _: table, text, flags=re.S)
open(readme, "w").write(text)
