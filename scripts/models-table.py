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
    if t["net"].get("modes", 1) > 1:
        size += f", K = {t['net']['modes']}" + (", still mode" if t["net"].get("still_mode") else "")
    scene = "ETH-hotel (eth + hotel)" if s["scene"] == "eth" and s["protocol"].startswith("paper") else s["scene"]
    serves = (f"ETH/UCY {scene} test split ({s['protocol']})" if s["protocol"] != "all"
              else "VRU, scenarios, user CSV")
    r = t.get("recipe", {})
    recipe = ("robust noise" if r.get("robust_noise") else "matched noise") + \
        (f", {r['mean_inputs']:g} mean inputs" if r.get("mean_inputs") else "") + \
        (", innovation input" if t["net"].get("nis_input") else "") + \
        (f", starts {r['starts']:g}" if r.get("starts") else "") + \
        (", redrawn" if t.get("redraw") else "")
    shrink = "yes" if s.get("shrink") else "no"
    total += s["train_seconds"]
    rows.append(f"| `{name}` | {kind} ({size}) | {s['protocol']} | {serves} | {recipe} | {shrink} | "
                f"{s['train_windows']} | {s['epochs_run']} of {t['epochs']} (patience {t['patience']}) | "
                f"{s['best_val_nll']:.3f} | {s['train_seconds'] / 60:.1f} |")
print("\n".join([
    "| model | kind | protocol | serves | training recipe | shrink | training windows | epochs run | "
    "best validation NLL | minutes |",
    "|---|---|---|---|---|---|---|---|---|---|",
    *rows,
    "",
    f"{len(rows)} models, {total / 60:.0f} minutes of training in all (two or three at a time, one core each; "
    "the minutes include fitting the shrink).",
]))
