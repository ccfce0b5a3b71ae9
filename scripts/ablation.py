#!/usr/bin/env python3
"""The ablation (the `ablation` section of docs/models.md): which training recipe makes the
networks generalise to sensing they never saw.

    scripts/ablation.py BIN [--train]

With --train, trains each variant on the zara1 leave-one-out fold (ensemble, M = 3,
8 epochs, patience 3; two at a time, one thread each) into data/models/experiments/
(a variant already there is kept). Then evaluates every variant, with and without its
shrink toward the filter, on data the variant never saw: zara1's test split with the
paper's simulated noise, zara1's test tracks clean with the filter told 5 %, and the
VRU real-world tracks; prints a markdown table of ratios to kf's ADE. Every figure comes
from a `pedcast eval ... --format json` command that the table lists; the shrink of each
variant is fitted anew by `pedcast tune` first."""
import json
import os
import subprocess
import sys

from evaltools import Runner, mean

BIN = sys.argv[1]
TRAIN = "--train" in sys.argv
OUT = "data/models/experiments"
VARIANTS = [
    ("paper", "the paper's recipe: white noise at the told level, CTS inputs", []),
    ("robust", "mismatched noise (matched / clean / white x0.25-2 / AR(1)), redrawn each epoch",
     ["--noise", "robust", "--redraw"]),
    ("robust-mean", "robust + half the inputs filter means, as at test time",
     ["--noise", "robust", "--redraw", "--mean-inputs", "0.5"]),
    ("robust-mean-aug", "robust-mean + mirroring, rescaling 0.5-2.5, scene balance 0.5",
     ["--noise", "robust", "--redraw", "--mean-inputs", "0.5", "--mirror", "--scale", "0.5..2.5",
      "--scene-balance", "0.5"]),
    ("robust-nis", "robust + the filter's normalised innovations as an input",
     ["--noise", "robust", "--redraw", "--nis-input"]),
    ("robust-mean-nis", "robust-mean + the filter's normalised innovations as an input",
     ["--noise", "robust", "--redraw", "--mean-inputs", "0.5", "--nis-input"]),
]
COMMON = ["--model", "ensemble", "--scene", "zara1", "--members", "3", "--epochs", "8", "--patience", "3"]
runner = Runner(BIN)
ev, commands = runner.ev, runner.commands


def path(name):
    return f"{OUT}/ablation-zara1-{name}"


def train_all():
    os.makedirs(OUT, exist_ok=True)
    todo = [(n, a) for n, _, a in VARIANTS if not os.path.exists(path(n) + ".json")]
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    while todo:
        batch, todo = todo[:2], todo[2:]
        procs = []
        for name, args in batch:
            cmd = [BIN, "train", *COMMON, *args, "--out", path(name)]
            print("$ " + " ".join(cmd[1:]), file=sys.stderr)
            procs.append(subprocess.Popen(cmd, env=env, stdout=sys.stderr))
        for p in procs:
            if p.wait() != 0:
                sys.exit("training failed")


CONDITIONS = [
    ("zara1 simulated 5 %", ["--scene", "zara1", "--r-level", "5"]),
    ("zara1 clean, told 5 %", ["--scene", "zara1", "--r-level", "5", "--sim-r-level", "0"]),
    ("VRU, told 5 %", ["--source", "vru", "--scene", "all", "--r-level", "5"]),
]

if TRAIN:
    train_all()
# The shrink toward the filter is fitted anew on the fold's validation windows (it is
# deterministic), so that every variant has the current gate.
for name, _, _ in VARIANTS:
    subprocess.run([BIN, "tune", "--model-file", path(name) + ".json"], check=True, stdout=sys.stderr)
kf = {c: ev("--model", "kf", *a) for c, a in CONDITIONS}
rows = []
for name, what, _ in VARIANTS:
    settings = json.load(open(path(name) + ".json"))
    for shrink in [False, True]:
        cells = [f"`{name}`", what, "yes" if shrink else "no"]
        for c, a in CONDITIONS:
            r = ev("--model", "ensemble", "--model-file", path(name) + ".json", *a,
                   *([] if shrink else ["--no-shrink"]))
            ade = mean(r, "ade") / mean(kf[c], "ade")
            cells.append(f"{ade:.3f}")
            if c.startswith("VRU"):
                worst = max(x["ade"] / y["ade"] for x, y in zip(r, kf[c]))
                cells.append(f"{worst:.3f}")
                cells.append(f"{mean(r, 'mace'):.3f}")
        cells.append(f"{settings['best_val_nll']:.3f}")
        rows.append(cells)
header = ["variant", "training", "shrink", *[f"ADE / kf, {c}" for c, _ in CONDITIONS[:2]],
          "ADE / kf, VRU mean", "ADE / kf, VRU worst behaviour", "MACE, VRU mean", "best val NLL"]
print("```")
print("\n".join(commands))
print("```\n")
print("Ratios below 1 beat the filter. Models: `" + " ".join(["pedcast train", *COMMON]) +
      " ...` with the flags of each variant, in `data/models/experiments/ablation-zara1-*`; "
      "kf's MACE on VRU: " + f"{mean(kf[CONDITIONS[2][0]], 'mace'):.3f}.\n")
print("| " + " | ".join(header) + " |")
print("|" + "---|" * len(header))
for r in rows:
    print("| " + " | ".join(r) + " |")
