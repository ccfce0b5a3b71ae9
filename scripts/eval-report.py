#!/usr/bin/env python3
"""Prints the README's evaluation section (scripts/eval-report.sh puts it between
<!-- eval:begin --> and <!-- eval:end -->) from pedcast's own output.

Every figure comes from a `pedcast eval ... --format json` command, listed above the
table it feeds. The paper's figures are copied from its Tables II and III and marked
as such."""
import math
import sys

from evaltools import Runner, f, mean, table

SCENES = ["eth", "hotel", "univ", "zara1", "zara2"]
LEVELS = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
runner = Runner(sys.argv[1])
ev, commands = runner.ev, runner.commands


def cmd_block(start):
    return runner.block(start)


md = []
# --- A. per scene, loo, R = 5 %
c0 = len(commands)
loo = {m: ev("--model", m, "--scene", "all", "--r-level", "5", *(["--calibration", "both"] if m != "cv" else []))
       for m in ["ensemble", "dropout", "kf", "cv"]}
md.append("## Per scene, leave-one-scene-out, R = 5 %\n")
md.append(cmd_block(c0))
md.append("\nADE, FDE, MPIW in m; PICP at 1 sigma (a calibrated Gaussian gives 0.393 for the "
          "predictive ellipse); NLL in nats per point; MACE over the nominal levels 0.1 ... 0.9, "
          "before and after offline recalibration on the validation split of the model's training data (never the "
          "test scene; per horizon step, under matched and mismatched noise), and under online recalibration "
          "(adaptive conformal inference along the test stream, gamma 0.03). PICP, MPIW and NLL are those of the "
          "offline-recalibrated regions. Perception RMSE: the square "
          "root of the perception error (the mean squared difference of the three covariance entries), the predicted sensing covariance against the filter's had the "
          "future been measured (zero for kf, whose prediction is that covariance).\n")
hdr = ["scene", "model", "ADE", "FDE", "PICP pred", "PICP total", "MPIW", "NLL", "MACE", "MACE recal",
       "MACE online", "perception RMSE (cm^2)"]


def prmse(r):
    return None if r.get("sensing_mse") is None else math.sqrt(r["sensing_mse"]) * 1e4

rows = []
for s in SCENES + ["mean"]:
    for m, rs in loo.items():
        r = next((x for x in rs if x["scene"] == s), None)
        if s == "mean":
            vals = {k: mean(rs, k) for k in ["ade", "fde", "picp_pred", "picp_total", "mpiw", "nll", "mace", "mace_recal",
                                             "mace_online"]}
            pr = [prmse(x) for x in rs]
            vals["prmse"] = None if any(p is None for p in pr) else sum(pr) / len(pr)
        else:
            vals = dict(r, prmse=prmse(r))
        name = f"**{s}**" if s == "mean" else s
        rows.append([name, m, f(vals["ade"]), f(vals["fde"]), f(vals["picp_pred"]), f(vals["picp_total"]),
                     f(vals["mpiw"]), f(vals["nll"]), f(vals["mace"]), f(vals["mace_recal"]), f(vals["mace_online"]),
                     f(vals["prmse"], 1)])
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

# --- B. both paper protocols on the paper's five scenes, with the paper's Table III
c0 = len(commands)
paper = {(p, m): ev("--model", m, "--scene", ",".join(SCENES), "--protocol", p, "--r-level", "5")
         for p in ["paper", "paper-windows"] for m in ["ensemble", "dropout", "kf", "cv"]}
md.append("\n## The paper's protocols on its five scenes, R = 5 %, beside the paper's Table III\n")
md.append(cmd_block(c0))
md.append("\nTwo within-scene protocols. `paper`: pedestrians split 80/20 (no walk on both sides); "
          "`paper-windows`: the paper's own split, sliding windows cut first and then split at random, so "
          "overlapping windows of one walk fall on both sides. `eth` is the paper's ETH set, the eth and hotel "
          "recordings pooled (1561 windows here against the paper's 1597). The difference between the two "
          "rows of a model is how much the overlap flatters the test figures. Each scene's networks "
          "(`paper-SCENE-ensemble`, M = 5, and `paper-SCENE-dropout`, and the same with `paper-windows-`) are "
          "trained on that scene's own training split by `scripts/train-shipped.sh paper`.\n")
table3 = {  # copied from the paper's Table III: ADE, FDE, PICP (total), MPIW
    ("ensemble", "eth"): (0.60, 1.11, 0.80, 2.23), ("ensemble", "hotel"): (0.40, 0.67, 0.88, 1.44),
    ("ensemble", "zara1"): (0.53, 0.97, 0.81, 1.82), ("ensemble", "zara2"): (0.56, 1.12, 0.87, 2.08),
    ("ensemble", "univ"): (0.25, 0.50, 0.93, 1.55),
    ("dropout", "eth"): (0.70, 1.20, 0.73, 2.38), ("dropout", "hotel"): (0.44, 0.66, 0.88, 1.46),
    ("dropout", "zara1"): (0.58, 1.00, 0.80, 1.83), ("dropout", "zara2"): (0.59, 1.15, 0.86, 2.06),
    ("dropout", "univ"): (0.27, 0.54, 0.94, 1.59),
}
rows = []
for s_ in SCENES:
    for m in ["ensemble", "dropout", "kf", "cv"]:
        for p in ["paper", "paper-windows"]:
            r = next(x for x in paper[(p, m)] if x["scene"] == s_)
            rows.append([s_, m, p, r["windows"], f(r["ade"]), f(r["fde"]), f(r["picp_total"]), f(r["mpiw"]),
                         f(r["nll"]), f(r["mace"])])
        if (m, s_) in table3:
            a, b, c, d = table3[(m, s_)]
            rows.append([s_, m, "paper's Table III (copied)", "-", f(a, 2), f(b, 2), f(c, 2), f(d, 2), "-", "-"])
md.append(table(["scene", "model", "protocol", "windows", "ADE", "FDE", "PICP total", "MPIW", "NLL", "MACE"], rows))
# Where the paper's ADE falls between our two protocols' (or beyond them), scene by scene.
summary = []
for m in ["ensemble", "dropout"]:
    for s_ in SCENES:
        ours = [next(x for x in paper[(p, m)] if x["scene"] == s_)["ade"] for p in ["paper", "paper-windows"]]
        summary.append(f"{m} {s_} {ours[0]:.2f} / {ours[1]:.2f} against {table3[(m, s_)][0]:.2f}")
md.append("\nADE by scene, ours under `paper` / `paper-windows` against the paper's: " + "; ".join(summary) + ".")

# --- C. Table II: separately trained ensembles, in both NLL forms
c0 = len(commands)
t2 = []
paper_t2 = {1: (-0.335, 0.214), 2: (-0.362, 0.205), 3: (-0.377, 0.205), 4: (-0.371, 0.208), 5: (-0.379, 0.200)}
for k in range(1, 6):
    extra = [] if k == 5 else ["--model-file", f"data/models/experiments/table2-paper-windows-eth-m{k}.json"]
    r = ev("--model", "ensemble", "--scene", "eth", "--protocol", "paper-windows", *extra)[0]
    t2.append([k, f(r["nll"]), f(r["nll_paper"]), f(r["mse"]), f(r["mse"] / 2), f(r["ade"]), f(r["mace"]),
               f(paper_t2[k][0]), f(paper_t2[k][1])])
kf2 = ev("--model", "kf", "--scene", "eth", "--protocol", "paper-windows")[0]
t2.append(["kf", f(kf2["nll"]), "-", f(kf2["mse"]), f(kf2["mse"] / 2), f(kf2["ade"]), f(kf2["mace"]), "-", "-"])
md.append("\n## Ensemble size (the paper's Table II), ETH-hotel, paper-windows protocol, R = 5 %\n")
md.append(cmd_block(c0))
ade3 = table3[("ensemble", "eth")][0]
md.append("\nAn ensemble of each size trained on its own (seed 10 + M, `scripts/train-shipped.sh table2`; M = 5 "
          "is the shipped `paper-windows-eth-ensemble`), as the paper did. Two forms of each figure, each named:\n\n"
          "- **NLL, mixture**: the NLL used everywhere else in these docs, of the ensemble's mixture (one Gaussian "
          "with the members' spread), per point, with the `log 2 pi` constant.\n"
          "- **NLL, paper's form**: the paper's training loss, `||y - mu||^2 / Sigma + log(Sigma) / 2` with no "
          "constant, read with the 2x2 covariance as the squared Mahalanobis distance plus half the "
          "log-determinant, of each network's own Gaussian, averaged over the networks of the ensemble (`nll_paper` "
          "in eval's JSON), on the test windows.\n"
          "- **MSE per point** is the mean squared position error (m^2); **MSE per coordinate** is half of it, the "
          "mean over x and y.\n\n"
          f"The paper's MSE is inferred to be per coordinate: by Jensen's inequality the MSE per point is at least "
          f"the ADE squared, and the paper's own ETH ensemble ADE (Table III, {ade3:.2f} m) gives at least "
          f"{ade3 ** 2:.2f} m^2, above every MSE of its Table II ({min(v[1] for v in paper_t2.values()):.3f} to "
          f"{max(v[1] for v in paper_t2.values()):.3f}); per coordinate the bound is {ade3 ** 2 / 2:.2f}, which they "
          f"meet. The paper does not say whether its NLL is on training or test windows; ours is on the test "
          f"windows.\n")
md.append(table(["M", "NLL, mixture", "NLL, paper's form", "MSE per point", "MSE per coordinate", "ADE", "MACE",
                 "paper NLL (copied)", "paper MSE (copied)"], t2))

# --- C2. CTS against FFBS
c0 = len(commands)
ffbs_model = "data/models/experiments/loo-zara1-ensemble-ffbs.json"
cts_model = "data/models/experiments/ablation-zara1-paper.json"
rows = []
for label, model in [("CTS (" + cts_model + ")", cts_model), ("FFBS (" + ffbs_model + ")", ffbs_model)]:
    r = ev("--model", "ensemble", "--scene", "zara1", "--r-level", "5", "--model-file", model, "--no-shrink")[0]
    rows.append([label, f(r["ade"]), f(r["fde"]), f(r["picp_pred"]), f(r["picp_total"]), f(r["nll"]), f(r["mace"])])
md.append("\n## Trajectory sampling for training: CTS against FFBS (zara1, ensemble M = 3, R = 5 %)\n")
md.append(cmd_block(c0))
md.append("\nThe paper's recipe (matched white noise, sampled inputs) with `--sampler cts` (the paper's, the "
          "default) and `--sampler ffbs` (exact joint smoothing samples), same seed and data, both without a "
          "shrink toward the filter; the CTS model ran 8 epochs, the FFBS model stopped after its best, the "
          "first (see [the method](method.md)).\n")
md.append(table(["training samples", "ADE", "FDE", "PICP pred", "PICP total", "NLL", "MACE"], rows))

# --- D. calibration
md.append("\n## Calibration of the ensemble (loo, R = 5 %, mean over scenes)\n")
md.append("From the per-scene rows above (`calibration`, `calibration_recal`, `calibration_online` in the JSON): "
          "the fraction of ground-truth points inside the chi-square(2) ellipse of each nominal level of the "
          "predictive covariance, before and after recalibration.\n")


def curve(rs, key):
    return [sum(r[key][i] for r in rs) / len(rs) for i in range(9)]


ens = loo["ensemble"]
md.append(table(["nominal"] + [f"{l:.1f}" for l in LEVELS],
                [["coverage"] + [f(c, 3) for c in curve(ens, "calibration")],
                 ["offline recalibration"] + [f(c, 3) for c in curve(ens, "calibration_recal")],
                 ["online recalibration"] + [f(c, 3) for c in curve(ens, "calibration_online")]]))


def svg(path, panels):
    w, h, pad = 300, 300, 40
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w * len(panels)}" height="{h + 60}" '
           'font-family="sans-serif" font-size="11">', f'<rect width="100%" height="100%" fill="white"/>']
    for i, (title, curves) in enumerate(panels):
        x0 = i * w
        sx = lambda v: x0 + pad + v * (w - 2 * pad)
        sy = lambda v: h - pad + 20 - v * (h - 2 * pad)
        out.append(f'<text x="{x0 + w / 2}" y="16" text-anchor="middle" font-size="13">{title}</text>')
        out.append(f'<rect x="{sx(0)}" y="{sy(1)}" width="{sx(1) - sx(0)}" height="{sy(0) - sy(1)}" fill="none" stroke="#888"/>')
        for t in [0, 0.25, 0.5, 0.75, 1]:
            out.append(f'<text x="{sx(t)}" y="{sy(0) + 14}" text-anchor="middle">{t:g}</text>')
            out.append(f'<text x="{sx(0) - 4}" y="{sy(t) + 4}" text-anchor="end">{t:g}</text>')
        out.append(f'<text x="{x0 + w / 2}" y="{h + 30}" text-anchor="middle">nominal level</text>')
        out.append(f'<line x1="{sx(0)}" y1="{sy(0)}" x2="{sx(1)}" y2="{sy(1)}" stroke="#bbb" stroke-dasharray="3,3"/>')
        for j, (label, colour, dash, pts) in enumerate(curves):
            xy = " ".join(f"{sx(a):.1f},{sy(c):.1f}" for a, c in zip([0] + LEVELS + [1], [0] + pts + [1]))
            out.append(f'<polyline points="{xy}" fill="none" stroke="{colour}" stroke-width="2" stroke-dasharray="{dash}"/>')
            out.append(f'<text x="{sx(0.04)}" y="{sy(0.96) + 13 * j}" fill="{colour}">{label}</text>')
        out.append(f'<text x="{x0 + 12}" y="{sy(0.5)}" transform="rotate(-90 {x0 + 12} {sy(0.5)})" '
                   'text-anchor="middle">coverage</text>')
    out.append("</svg>")
    open(path, "w").write("\n".join(out) + "\n")


# --- E. out of distribution
c0 = len(commands)
ood = {}
for src in ["vru", "scenarios"]:
    for m in ["ensemble", "dropout", "kf", "cv"]:
        ood[(src, m)] = ev("--model", m, "--source", src, "--scene", "all", "--r-level", "5",
                           *(["--calibration", "both"] if m != "cv" else []))
md.append("\n## Out of distribution: the all-scene models on VRU tracks and built-in scenarios\n")
md.append(cmd_block(c0))
md.append("\nThe VRU tracks are used as recorded (their own sensor noise; the R level sets only the "
          "filter's R); the scenarios get simulated noise at 5 %. Offline recalibration is fitted on the all-scene "
          "models' ETH/UCY validation pedestrians; PICP and NLL are those of the recalibrated regions.\n")
rows = []
for (src, m), rs in ood.items():
    for r in rs:
        rows.append([src, r["scene"], m, r["windows"], f(r["ade"]), f(r["fde"]), f(r["picp_total"]), f(r["nll"]),
                     f(r["mace"]), f(r["mace_recal"]), f(r["mace_online"])])
md.append(table(["source", "scene", "model", "windows", "ADE", "FDE", "PICP total", "NLL", "MACE", "MACE recal",
                 "MACE online"], rows))

# --- E1. the standing pedestrians pooled
c0 = len(commands)
standing = {m: ev("--model", m, "--source", "vru", "--scene", "starting,waiting,standing", "--r-level", "5",
                  "--calibration", "both") for m in ["ensemble", "dropout", "kf"]}
md.append("\n## VRU's standing pedestrians pooled (`--scene standing`)\n")
md.append(cmd_block(c0))
md.append("\nA pedestrian who stands still for the observed 3.2 s either stays (`waiting`) or walks off "
          "(`starting`), and nothing in the observed positions tells the two apart: a forecaster that is "
          "calibrated over standing pedestrians must be too wide for those who stay and too narrow for those who "
          "start, so per-behaviour calibration is out of reach from positions alone. `standing` pools the two "
          "behaviours into one test stream (in time order, as every online figure here), where calibration is a "
          "fair ask.\n")
rows = []
for m, rs in standing.items():
    for r in rs:
        rows.append([r["scene"], m, r["windows"], f(r["picp_pred"]), f(r["mace"]), f(r["mace_recal"]),
                     f(r["mace_online"])])
md.append(table(["behaviour", "model", "windows", "PICP pred", "MACE", "MACE recal", "MACE online"], rows))
pooled = {m: next(x for x in rs if x["scene"] == "standing") for m, rs in standing.items()}
md.append("\nPooled, online recalibration gives MACE " + ", ".join(
    f"{pooled[m]['mace_online']:.3f} ({m})" for m in ["ensemble", "dropout", "kf"]) + ".")

# --- E1b. online recalibration's step size
c0 = len(commands)
gammas = ["0.02", "0.03", "0.05"]
aci = {(src, m, g): ev("--model", m, *(["--source", "vru"] if src == "vru" else []), "--scene", "all", "--r-level", "5",
                       "--calibration", "online", "--aci-gamma", g)
       for src in ["loo", "vru"] for m in ["ensemble", "dropout"] for g in gammas}
md.append("\n## Online recalibration's step size gamma (MACE online, R = 5 %)\n")
md.append(cmd_block(c0))
md.append("\nAdaptive conformal inference's long-run gap to the nominal coverage shrinks as `1 / (gamma T)` over a "
          "stream of `T` forecasts, so the short VRU streams (85 to 656 windows) need a larger gamma than the loo "
          "scenes; a larger gamma also makes the regions' size follow the recent misses more closely. The default "
          "is 0.03 (it was 0.02).\n")
rows = []
for src in ["loo", "vru"]:
    for r in aci[(src, "ensemble", gammas[0])]:
        s_ = r["scene"]
        cells = [src, s_]
        for m in ["ensemble", "dropout"]:
            for g in gammas:
                cells.append(f(next(x for x in aci[(src, m, g)] if x["scene"] == s_)["mace_online"]))
        rows.append(cells)
md.append(table(["source", "scene"] + [f"{m}, gamma {g}" for m in ["ensemble", "dropout"] for g in gammas], rows))

# --- E2. never worse than the filter, per source
c0 = len(commands)
clean = {m: ev("--model", m, "--source", "scenarios", "--scene", "all", "--r-level", "5", "--sim-r-level", "0")
         for m in ["ensemble", "dropout", "kf"]}
clean_loo = {m: ev("--model", m, "--scene", "all", "--r-level", "5", "--sim-r-level", "0")
             for m in ["ensemble", "dropout", "kf"]}
auto_vru = {m: ev("--model", m, "--source", "vru", "--scene", "all", "--r-level", "auto")
            for m in ["ensemble", "dropout", "kf", "cv"]}
md.append("\n## Against the filter, per source (ADE over kf's ADE; below 1 beats the filter)\n")
md.append(cmd_block(c0))
md.append("\n(and the R = 5 % commands above). `clean, told 5 %`: the tracks without added noise, the filter "
          "told 5 % (a sensor better than the user says); `auto`: the R level and q estimated from the observed "
          "samples.\n")
rows = []
def ratio_rows(label, by_model):
    for r_kf in by_model["kf"]:
        cells = [label, r_kf["scene"]]
        for m in ["ensemble", "dropout"]:
            r = next(x for x in by_model[m] if x["scene"] == r_kf["scene"])
            cells += [f(r["ade"] / r_kf["ade"]), f(r["fde"] / r_kf["fde"])]
        rows.append(cells)
ratio_rows("ETH/UCY loo, 5 %", loo)
ratio_rows("ETH/UCY loo, clean, told 5 %", clean_loo)
ratio_rows("VRU, told 5 %", {m: ood[("vru", m)] for m in ["ensemble", "dropout", "kf"]})
ratio_rows("VRU, auto", auto_vru)
ratio_rows("scenarios, 5 %", {m: ood[("scenarios", m)] for m in ["ensemble", "dropout", "kf"]})
ratio_rows("scenarios, clean, told 5 %", clean)
md.append(table(["source", "scene", "ensemble ADE / kf", "ensemble FDE / kf", "dropout ADE / kf",
                 "dropout FDE / kf"], rows))

# --- E3. the sensor's noise, estimated
c0 = len(commands)
sim = {p: ev("--model", "kf", "--scene", "all", "--r-level", "auto", "--sim-r-level", p) for p in ["2", "5", "10"]}
fixed_vru = {p: ev("--model", "kf", "--source", "vru", "--scene", "all", "--r-level", p) for p in ["0", "2", "10"]}
md.append("\n## The sensor's noise, estimated (`--r-level auto`)\n")
md.append(cmd_block(c0))
md.append("\n(and the VRU commands above). The R level and q that maximise the filter's innovation likelihood "
          "on the observed samples of the test windows. On ETH/UCY with simulated noise at a known level:\n")
rows = []
for p, rs in sim.items():
    rows.append([f"{p} %"] + [f"{r['r_level']:.2f} %" for r in rs] +
                [f"{max(abs(r['r_level'] / float(p) - 1) for r in rs) * 100:.1f} %"])
md.append(table(["simulated"] + [f"estimated, {s}" for s in SCENES] + ["largest error"], rows))
md.append("\nOn the VRU behaviours (their own sensor noise), with kf's and the ensemble's ADE at `auto` and at "
          "fixed told levels:\n")
rows = []
for r in auto_vru["kf"]:
    s = r["scene"]
    pick = lambda rs: next(x for x in rs if x["scene"] == s)
    e = pick(auto_vru["ensemble"])
    rows.append([s, f"{r['r_level']:.2f} %", f(r["q"], 4), f(r["ade"]), f(e["ade"])] +
                [f(pick(fixed_vru[p])["ade"]) for p in ["0", "2"]] + [f(pick(ood[("vru", "kf")])["ade"])] +
                [f(pick(fixed_vru["10"])["ade"])])
md.append(table(["behaviour", "estimated R level", "estimated q", "kf ADE at auto", "ensemble ADE at auto",
                 "kf ADE at 0 %", "kf ADE at 2 %", "kf ADE at 5 %", "kf ADE at 10 %"], rows))

# --- F. R sweep: every level as forecast (no recalibration), so that PICP and NLL
# compare across levels; cv at 5 % has no regions, so the 5 % table's rows serve it.
c0 = len(commands)
rows = []
for p in ["0", "2", "5", "10", "20"]:
    for m in ["ensemble", "kf", "cv"]:
        if p == "0" and m in ("ensemble", "cv"):
            rs = ens0 if m == "ensemble" else cv0
        elif p == "5" and m == "cv":
            rs = loo[m]
        else:
            rs = ev("--model", m, "--scene", "all", "--r-level", p)
        rows.append([f"{p} %", m, f(mean(rs, "ade")), f(mean(rs, "fde")), f(mean(rs, "picp_pred")),
                     f(mean(rs, "picp_total")), f(mean(rs, "nll")), f(mean(rs, "mace"))])
md.append("\n## How the metrics move with the R level (loo, mean over the five scenes)\n")
md.append(cmd_block(c0) + "\n\n(and the R = 0 % commands above; every level without recalibration, unlike the "
          "5 % tables above, whose PICP and NLL are those of the offline-recalibrated regions)\n")
md.append(table(["R level", "model", "ADE", "FDE", "PICP pred", "PICP total", "NLL", "MACE"], rows))

vru_e, vru_k = ood[("vru", "ensemble")], ood[("vru", "kf")]
svg("docs/calibration.svg", [
    ("ETH/UCY loo, R = 5 %, mean of 5 scenes", [
        ("ensemble", "#1f4fd1", "", curve(loo["ensemble"], "calibration")),
        ("ensemble, offline recal.", "#1f9d55", "", curve(loo["ensemble"], "calibration_recal")),
        ("ensemble, online recal.", "#c0392b", "5,3", curve(loo["ensemble"], "calibration_online")),
        ("kf", "#777", "2,2", curve(loo["kf"], "calibration"))]),
    ("VRU (all-scene models), told 5 %", [
        ("ensemble", "#1f4fd1", "", curve(vru_e, "calibration")),
        ("ensemble, offline recal.", "#1f9d55", "", curve(vru_e, "calibration_recal")),
        ("ensemble, online recal.", "#c0392b", "5,3", curve(vru_e, "calibration_online")),
        ("kf", "#777", "2,2", curve(vru_k, "calibration"))]),
])
md.insert(md.index(next(x for x in md if x.startswith("\n## Out of distribution"))),
          "\n![Calibration curves: coverage against nominal level, before and after recalibration]"
          "(calibration.svg)\n\n`docs/calibration.svg`, drawn by scripts/eval-report.py from the rows of the "
          "tables above and below (means of the `calibration*` arrays).\n")
print("\n".join(md))
print(f"made the evaluation section ({len(commands)} commands)", file=sys.stderr)
