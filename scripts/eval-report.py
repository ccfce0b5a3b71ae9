#!/usr/bin/env python3
"""Prints the README's evaluation section (scripts/eval-report.sh puts it between
<!-- eval:begin --> and <!-- eval:end -->) from pedcast's own output.

Every figure comes from a `pedcast eval ... --format json` command, listed above the
table it feeds. The paper's figures are copied from its Tables II and III and marked
as such."""
import json
import math
import re
import subprocess
import sys
import time

BIN = sys.argv[1]
SCENES = ["eth", "hotel", "univ", "zara1", "zara2"]
LEVELS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
commands = []


def ev(*args):
    cmd = ["eval", *args, "--format", "json"]
    commands.append("pedcast " + " ".join(cmd))
    t0 = time.time()
    out = subprocess.run([BIN, *cmd], check=True, capture_output=True, text=True).stdout
    print(f"{time.time() - t0:6.1f} s  pedcast {' '.join(cmd)}", file=sys.stderr)
    return json.loads(out)


def f(x, d=3):
    return "-" if x is None else f"{x:.{d}f}"


def mean(rows, key):
    vals = [r[key] for r in rows]
    return None if any(v is None for v in vals) else sum(vals) / len(vals)


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def cmd_block(start):
    return "```\n" + "\n".join(commands[start:]) + "\n```"


md = []
# --- A. per scene, loo, R = 5 %
c0 = len(commands)
loo = {m: ev("--model", m, "--scene", "all", "--r-level", "5", *(["--recalibrate"] if m != "cv" else []))
       for m in ["ensemble", "dropout", "kf", "cv"]}
md.append("### Per scene, leave-one-scene-out, R = 5 %\n")
md.append(cmd_block(c0))
md.append("\nADE, FDE, MPIW in m; PICP at 1 sigma (a calibrated Gaussian gives 0.393 for the "
          "predictive ellipse); NLL in nats per point; MACE over the nominal levels 0.1 ... 0.9, "
          "before and after split-conformal recalibration on the validation split. Perception RMSE: the square "
          "root of SPEC 5's perception error, the predicted sensing covariance against the filter's had the "
          "future been measured (zero for kf, whose prediction is that covariance).\n")
hdr = ["scene", "model", "ADE", "FDE", "PICP pred", "PICP total", "MPIW", "NLL", "MACE", "MACE recal",
       "perception RMSE (cm^2)"]


def prmse(r):
    return None if r.get("sensing_mse") is None else math.sqrt(r["sensing_mse"]) * 1e4

rows = []
for s in SCENES + ["mean"]:
    for m, rs in loo.items():
        r = next((x for x in rs if x["scene"] == s), None)
        if s == "mean":
            vals = {k: mean(rs, k) for k in ["ade", "fde", "picp_pred", "picp_total", "mpiw", "nll", "mace", "mace_recal"]}
            pr = [prmse(x) for x in rs]
            vals["prmse"] = None if any(p is None for p in pr) else sum(pr) / len(pr)
        else:
            vals = dict(r, prmse=prmse(r))
        name = f"**{s}**" if s == "mean" else s
        rows.append([name, m, f(vals["ade"]), f(vals["fde"]), f(vals["picp_pred"]), f(vals["picp_total"]),
                     f(vals["mpiw"]), f(vals["nll"]), f(vals["mace"]), f(vals["mace_recal"]), f(vals["prmse"], 1)])
md.append(table(hdr, rows))

# Aim: >= 10 % lower mean ADE and FDE than cv.
c0 = len(commands)
cv0 = ev("--model", "cv", "--scene", "all", "--r-level", "0")
ens0 = ev("--model", "ensemble", "--scene", "all", "--r-level", "0")
aims = []
for label, ens, cv in [("R = 0 %", ens0, cv0), ("R = 5 %", loo["ensemble"], loo["cv"])]:
    for k in ["ade", "fde"]:
        e, c = mean(ens, k), mean(cv, k)
        aims.append([label, k.upper(), f(e), f(c), f"{100 * (e - c) / c:+.1f} %"])
md.append("\n**Against constant velocity** (the aim is at least 10 % lower mean ADE and FDE):\n")
md.append(cmd_block(c0))
md.append(table(["R level", "metric", "ensemble", "cv", "change"], aims))
per_scene = []
for s in SCENES:
    e = next(x for x in ens0 if x["scene"] == s)
    c = next(x for x in cv0 if x["scene"] == s)
    per_scene.append([s, f(e["ade"]), f(c["ade"]), f"{100 * (e['ade'] - c['ade']) / c['ade']:+.1f} %",
                      f(e["fde"]), f(c["fde"]), f"{100 * (e['fde'] - c['fde']) / c['fde']:+.1f} %"])
md.append("\nPer scene at R = 0 %:\n")
md.append(table(["scene", "ensemble ADE", "cv ADE", "change", "ensemble FDE", "cv FDE", "change"], per_scene))

# --- B. paper protocol, eth and hotel, with the paper's Table III
c0 = len(commands)
paper = {m: ev("--model", m, "--scene", "eth,hotel", "--protocol", "paper", "--r-level", "5")
         for m in ["ensemble", "dropout", "kf", "cv"]}
md.append("\n### The paper's protocol (eth, hotel), R = 5 %, beside the paper's Table III\n")
md.append(cmd_block(c0))
table3 = {  # copied from the paper's Table III: ADE, FDE, PICP (total), MPIW
    ("ensemble", "eth"): (0.60, 1.11, 0.80, 2.23), ("ensemble", "hotel"): (0.40, 0.67, 0.88, 1.44),
    ("ensemble", "zara1"): (0.53, 0.97, 0.81, 1.82), ("ensemble", "zara2"): (0.56, 1.12, 0.87, 2.08),
    ("ensemble", "univ"): (0.25, 0.50, 0.93, 1.55),
    ("dropout", "eth"): (0.70, 1.20, 0.73, 2.38), ("dropout", "hotel"): (0.44, 0.66, 0.88, 1.46),
    ("dropout", "zara1"): (0.58, 1.00, 0.80, 1.83), ("dropout", "zara2"): (0.59, 1.15, 0.86, 2.06),
    ("dropout", "univ"): (0.27, 0.54, 0.94, 1.59),
}
rows = []
for s in ["eth", "hotel"]:
    for m, rs in paper.items():
        r = next(x for x in rs if x["scene"] == s)
        rows.append([s, m, "ours", r["windows"], f(r["ade"]), f(r["fde"]), f(r["picp_total"]), f(r["mpiw"]),
                     f(r["nll"]), f(r["mace"])])
        if (m, s) in table3:
            a, b, c, d = table3[(m, s)]
            rows.append([s, m, "paper (copied)", "-", f(a, 2), f(b, 2), f(c, 2), f(d, 2), "-", "-"])
md.append(table(["scene", "model", "from", "windows", "ADE", "FDE", "PICP total", "MPIW", "NLL", "MACE"], rows))
md.append("\nThe paper's Table III for the other scenes (copied; its protocol differs from ours): " + "; ".join(
    f"{m} {s} {a:.2f}/{b:.2f}/{c:.2f}/{d:.2f}" for (m, s), (a, b, c, d) in table3.items() if s not in ("eth", "hotel"))
    + " (ADE/FDE/PICP/MPIW).")

# --- C. Table II analogue
c0 = len(commands)
t2 = []
paper_t2 = {1: (-0.335, 0.214), 2: (-0.362, 0.205), 3: (-0.377, 0.205), 4: (-0.371, 0.208), 5: (-0.379, 0.200)}
for k in range(1, 6):
    r = ev("--model", "ensemble", "--scene", "eth", "--protocol", "paper", "--members", str(k))[0]
    lr = ev("--model", "ensemble", "--scene", "eth", "--members", str(k))[0] if k <= 3 else None
    t2.append([k, f(r["nll"]), f(r["mse"]), f(lr["nll"]) if lr else "-", f(lr["mse"]) if lr else "-",
               f(paper_t2[k][0]), f(paper_t2[k][1])])
md.append("\n### Ensemble size on eth (the paper's Table II analogue), R = 5 %\n")
md.append(cmd_block(c0))
md.append("\nMembers 1..K of one ensemble (M = 5 on the paper protocol, M = 3 under loo). MSE is the mean "
          "squared position error (m^2).\n")
md.append(table(["M", "NLL (paper protocol)", "MSE (paper protocol)", "NLL (loo)", "MSE (loo)",
                 "paper NLL (copied)", "paper MSE (copied)"], t2))

# --- C2. CTS against FFBS
c0 = len(commands)
ffbs_model = "data/models/experiments/loo-zara1-ensemble-ffbs.json"
rows = []
for label, extra in [("CTS (shipped loo-zara1-ensemble)", []), ("FFBS (" + ffbs_model + ")", ["--model-file", ffbs_model])]:
    r = ev("--model", "ensemble", "--scene", "zara1", "--r-level", "5", *extra)[0]
    rows.append([label, f(r["ade"]), f(r["fde"]), f(r["picp_pred"]), f(r["picp_total"]), f(r["nll"]), f(r["mace"])])
md.append("\n### Trajectory sampling for training: CTS against FFBS (zara1, ensemble M = 3, R = 5 %)\n")
md.append(cmd_block(c0))
md.append("\nThe same settings, seed and data, trained with `--sampler cts` (the paper's, the default) and "
          "`--sampler ffbs` (exact joint smoothing samples):\n")
md.append(table(["training samples", "ADE", "FDE", "PICP pred", "PICP total", "NLL", "MACE"], rows))

# --- D. calibration
md.append("\n### Calibration of the ensemble (loo, R = 5 %, mean over scenes)\n")
md.append("From the per-scene rows above (`calibration`, `calibration_recal` in the JSON): the fraction of "
          "ground-truth points inside the chi-square(2) ellipse of each nominal level of the predictive "
          "covariance, before and after recalibration.\n")
ens = loo["ensemble"]
cal = [sum(r["calibration"][i] for r in ens) / len(ens) for i in range(9)]
rec = [sum(r["calibration_recal"][i] for r in ens) / len(ens) for i in range(9)]
md.append(table(["nominal"] + [f"{l:.1f}" for l in LEVELS],
                [["coverage"] + [f(c, 3) for c in cal], ["recalibrated"] + [f(c, 3) for c in rec]]))

# --- E. out of distribution
c0 = len(commands)
ood = {}
for src in ["vru", "scenarios"]:
    for m in ["ensemble", "dropout", "kf", "cv"]:
        ood[(src, m)] = ev("--model", m, "--source", src, "--scene", "all", "--r-level", "5")
md.append("\n### Out of distribution: the all-scene models on VRU tracks and built-in scenarios\n")
md.append(cmd_block(c0))
md.append("\nThe VRU tracks are used as recorded (their own sensor noise; the R level sets only the "
          "filter's R); the scenarios get simulated noise at 5 %.\n")
rows = []
for (src, m), rs in ood.items():
    for r in rs:
        rows.append([src, r["scene"], m, r["windows"], f(r["ade"]), f(r["fde"]), f(r["picp_total"]), f(r["nll"]),
                     f(r["mace"])])
md.append(table(["source", "scene", "model", "windows", "ADE", "FDE", "PICP total", "NLL", "MACE"], rows))

# --- F. R sweep
c0 = len(commands)
rows = []
for p in ["0", "2", "5", "10", "20"]:
    for m in ["ensemble", "kf", "cv"]:
        rs = loo[m] if p == "5" else (ens0 if (p == "0" and m == "ensemble") else (cv0 if (p == "0" and m == "cv")
                                                                                  else ev("--model", m, "--scene", "all", "--r-level", p)))
        rows.append([f"{p} %", m, f(mean(rs, "ade")), f(mean(rs, "fde")), f(mean(rs, "picp_pred")),
                     f(mean(rs, "picp_total")), f(mean(rs, "nll")), f(mean(rs, "mace"))])
md.append("\n### How the metrics move with the R level (loo, mean over the five scenes)\n")
md.append(cmd_block(c0) + "\n\n(and the R = 0 % and 5 % commands above)\n")
md.append(table(["R level", "model", "ADE", "FDE", "PICP pred", "PICP total", "NLL", "MACE"], rows))

print("\n".join(md))
print(f"made the evaluation section ({len(commands)} commands)", file=sys.stderr)
