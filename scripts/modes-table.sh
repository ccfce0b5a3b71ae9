#!/usr/bin/env bash
# Several futures, measured: the shipped ensembles (K = 20 modes per member) and MC
# dropout (K = 6 per pass) against those of one mode (K = 1, shipped before them,
# data/models/experiments/loo-SCENE-k1-ensemble, -k1-dropout), the ensembles of K = 6
# (shipped before the K = 20 ones, loo-SCENE-k6-ensemble) and other networks of K modes
# (data/models/experiments/loo-SCENE-kK-ensemble and all-kK-ensemble, made by
# `scripts/train-shipped.sh modes`) and kf.
#
#   scripts/modes-table.sh [--docs] [K ...]      (default K: 20m1 6; KmN: M = N members)
#
# 1. Best of 20 per loo scene at R = 0: sampled paths (min_ade / min_fde) and, for K
#    modes, the mode means (min_ade_modes / min_fde_modes); the published means beside
#    them, named as such (their own papers' figures, not measured here).
# 2. The mean and the fit per loo scene at R = 0 and 5 %: ADE, FDE, nll (moment
#    Gaussian), nll_mixture, nll_kde, PICP total, MACE and online MACE.
# 3. VRU by behaviour (the all-scene models, R = 5 %): miss rate, PICP total before
#    recalibration, NLL (mixture) and minFDE; the shipped all-scene ensemble is K = 20
#    trained with --starts 0.8; also K = 6 with the same starts, without them and with
#    --starts 0.1, 0.3 and 0.6 (all-k6-starts80-ensemble, all-k6-ensemble,
#    all-k6-startsNN-ensemble) where they are there.
# 4. K side by side on hotel (K = 1, 3, 6, 12, 20, and 6 without --still-mode, where
#    trained): the mean, best of 20, NLL and MACE at R = 0, and the cost: `pedcast bench
#    --part train` (one member, the same epoch) and the trained models' seconds per epoch.
# 5. The paper protocols (both, R = 5 %, the paper's five scenes): the shipped one-mode
#    ensembles (M = 5) against the same at K = 6 (data/models/experiments/
#    PROTOCOL-SCENE-k6-ensemble, `scripts/train-shipped.sh paper-modes`), beside the
#    paper's Table III (copied, as scripts/eval-report.py has it).
# Prints markdown; --docs also puts 1-3 into docs/evaluation.md and 4 and 5 into
# docs/models.md (their modes sections).
set -euo pipefail
cd "$(dirname "$0")/.."
docs=false
if [[ ${1:-} == --docs ]]; then docs=true; shift; fi
if (($#)); then ks=("$@"); else ks=(20m1 6); fi
e=data/models/experiments
source scripts/pedcast-bin.sh
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
run() { # file, eval args...
  local f=$1; shift
  "$bin" eval "$@" --calibration online --format json > "$tmp/$f.json"
}
for s in eth hotel univ zara1 zara2; do
  for r in 0 5; do
    run "kf-$s-$r" --model kf --scene "$s" --r-level "$r"
    run "k1-$s-$r" --model ensemble --model-file "$e/loo-$s-k1-ensemble.json" --scene "$s" --r-level "$r"
    run "k20-$s-$r" --model ensemble --scene "$s" --r-level "$r"
    run "dk1-$s-$r" --model dropout --model-file "$e/loo-$s-k1-dropout.json" --scene "$s" --r-level "$r"
    run "dk6-$s-$r" --model dropout --scene "$s" --r-level "$r"
    for k in "${ks[@]}"; do
      f="$e/loo-$s-k$k-ensemble.json"
      [[ -f $f ]] && run "k$k-$s-$r" --model ensemble --model-file "$f" --scene "$s" --r-level "$r"
    done
  done
done
for s in hotel; do
  for k in 3 6 6-nostill 12; do
    f="$e/loo-$s-k$k-ensemble.json"
    [[ -f $f && ! -f $tmp/k$k-$s-0.json ]] && run "k$k-$s-0" --model ensemble --model-file "$f" --scene "$s" --r-level 0
  done
done
"$bin" bench --part train --format json > "$tmp/bench.json"
# Per window on hotel at R = 0, for the standing pedestrians' drift.
"$bin" eval --model ensemble --model-file "$e/loo-hotel-k1-ensemble.json" --scene hotel --r-level 0 --per window --samples 0 \
  --format json > "$tmp/win-k1.json"
"$bin" eval --model ensemble --scene hotel --r-level 0 --per window --samples 0 --format json > "$tmp/win-k20.json"
for k in 6 6-nostill; do
  f="$e/loo-hotel-k$k-ensemble.json"
  [[ -f $f ]] && "$bin" eval --model ensemble --model-file "$f" --scene hotel --r-level 0 --per window --samples 0 --format json > "$tmp/win-k$k.json"
done
for p in paper paper-windows; do
  run "paper-k1-$p" --model ensemble --scene eth,hotel,univ,zara1,zara2 --protocol "$p" --r-level 5
  for s in eth hotel univ zara1 zara2; do
    f="$e/$p-$s-k6-ensemble.json"
    [[ -f $f ]] && run "paper-k6-$p-$s" --model ensemble --model-file "$f" --scene "$s" --protocol "$p" --r-level 5
  done
done
behaviours=moving,starting,stopping,waiting
run "kf-vru" --model kf --source vru --scene "$behaviours"
run "k1-vru" --model ensemble --model-file "$e/all-k1-ensemble.json" --source vru --scene "$behaviours"
run "k20-vru" --model ensemble --source vru --scene "$behaviours"
run "dk1-vru" --model dropout --model-file "$e/all-k1-dropout.json" --source vru --scene "$behaviours"
run "dk6-vru" --model dropout --source vru --scene "$behaviours"
for k in 20m1 6-starts80 6-nostarts 6-starts10 6-starts30 6-starts60 20m1-starts60 6-starts80-floor12; do
  f="$e/all-k${k/-nostarts/}-ensemble.json"
  [[ -f $f ]] && run "k$k-vru" --model ensemble --model-file "$f" --source vru --scene "$behaviours"
done
table=$(python3 - "$tmp" "${ks[@]}" <<'PY'
import json, os, sys
tmp, ks = sys.argv[1], sys.argv[2:]
scenes = ["eth", "hotel", "univ", "zara1", "zara2"]
def rows(name):
    p = f"{tmp}/{name}.json"
    return json.load(open(p)) if os.path.exists(p) else None
def one(name):
    r = rows(name)
    return r[0] if r else None
models = ["kf", "k1", "k20", "dk1", "dk6"] + [f"k{k}" for k in ks]
label = {"kf": "kf", "k1": "ensemble, K = 1 (shipped before)", "k20": "ensemble, K = 20 (shipped)",
         "dk1": "MC dropout, K = 1 (shipped before)", "dk6": "MC dropout, K = 6 (shipped)"}
for k in ks:
    # `20m1`: one network (M = 1) of 20 modes.
    label[f"k{k}"] = f"one network, K = {k[:-2]}" if k.endswith("m1") else f"ensemble, K = {k}"
label["k6"] = "ensemble, K = 6 (shipped before)"
have = [m for m in models if all(one(f"{m}-{s}-0") for s in scenes)]
f2 = lambda v: "-" if v is None else f"{v:.3f}"
def pair(r, a, b):
    return f"{f2(r[a])} / {f2(r[b])}"
print("Best of 20 on the loo test windows at R = 0 (minADE20 / minFDE20, m): sampled paths, and for a network")
print("of several modes its mode means (no noise added: all of the M x K where there are at most 20, else the 20")
print("that stand for them, a weighted k-medoids; MC dropout's K modes merged over its passes).")
print()
print("| model | paths from | " + " | ".join(scenes) + " | mean |")
print("|" + "---|" * (len(scenes) + 3))
for m in have:
    forms = [("min_ade", "min_fde", "20 sampled paths")]
    if m not in ("kf", "k1", "dk1"):
        forms.append(("min_ade_modes", "min_fde_modes", "the mode means"))
    for a, b, what in forms:
        rs = [one(f"{m}-{s}-0") for s in scenes]
        mean_a = sum(r[a] for r in rs) / len(rs)
        mean_b = sum(r[b] for r in rs) / len(rs)
        print(f"| {label[m]} | {what} | " + " | ".join(pair(r, a, b) for r in rs) + f" | {mean_a:.3f} / {mean_b:.3f} |")
for name, a, b in [("EqMotion", 0.21, 0.35), ("LED", 0.21, 0.33), ("SingularTrajectory", 0.21, 0.32), ("MoFlow", 0.20, 0.32)]:
    print(f"| {name} (published mean) | its own best of 20 | " + " | ".join("-" for _ in scenes) + f" | {a:.2f} / {b:.2f} |")
print()
print("The mean and the fit on the same windows (per scene; `nll` is the moment Gaussian's, `nll_mixture` the")
print("mixture's, `nll_kde` the 20 paths' kernel density's; `mace_online` under online recalibration).")
print()
keys = ["ade", "fde", "nll", "nll_mixture", "nll_kde", "picp_total", "mace", "mace_online"]
print("| model | R level | " + " | ".join(["scene"] + keys) + " |")
print("|" + "---|" * (len(keys) + 3))
for r in ["0", "5"]:
    for s in scenes + ["mean"]:
        for m in have:
            if s == "mean":
                rs = [one(f"{m}-{x}-{r}") for x in scenes]
                vals = [None if any(x[k] is None for x in rs) else sum(x[k] for x in rs) / len(rs) for k in keys]
            else:
                x = one(f"{m}-{s}-{r}")
                vals = [x[k] for k in keys]
            print(f"| {label[m]} | {r} % | {s} | " + " | ".join(f2(v) for v in vals) + " |")
print()
label["k20"] = "ensemble, K = 20, --starts 0.8 (shipped)"
label["dk6"] = "MC dropout, K = 6, --starts 0.8 (shipped)"
label["k20m1"] = "one network, K = 20"
label["k6-starts80"] = "K = 6, --starts 0.8 (shipped before)"
label["k6-nostarts"] = "K = 6, no starts"
label["k6-starts10"] = "K = 6, --starts 0.1"
label["k6-starts30"] = "K = 6, --starts 0.3"
label["k6-starts60"] = "K = 6, --starts 0.6"
label["k20m1-starts60"] = "one network, K = 20, --starts 0.6"
label["k6-starts80-floor12"] = "K = 6, --starts 0.8, --speed-floor 1.2"
models += ["k6-starts80", "k6-nostarts", "k6-starts10", "k6-starts30", "k6-starts60", "k20m1-starts60",
           "k6-starts80-floor12"]
vru = {m: rows(f"{m}-vru") for m in dict.fromkeys(models)}
vm = [m for m in dict.fromkeys(models) if vru[m]]
print("VRU by behaviour (the all-scene models, R = 5 %; `miss_rate`: the best of 20 paths ends over 2 m off, and")
print("`(modes)` the same of the mode means, at most 20 that stand for the mixture;")
print("PICP total before recalibration, nominal 0.393; NLL under the mixture).")
print()
print("| behaviour | " + " | ".join(f"{label[m]}: miss (modes) / PICP total / NLL / minFDE" for m in vm) + " |")
print("|" + "---|" * (len(vm) + 1))
for i, b in enumerate(vru["kf"]):
    cells = []
    for m in vm:
        x = vru[m][i]
        cells.append(f"{f2(x['miss_rate'])} ({f2(x['miss_rate_modes'])}) / {f2(x['picp_total'])} / {f2(x['nll_mixture'])} / {f2(x['min_fde'])}")
    print(f"| {b['scene']} ({b['windows']} windows) | " + " | ".join(cells) + " |")
PY
)
ktable=$(python3 - "$tmp" <<'PY'
import json, os, sys
tmp = sys.argv[1]
bench = json.load(open(f"{tmp}/bench.json"))
rate = {"1": bench["train_windows_per_s_m1"], "3": bench["train_windows_per_s_m1_k3"],
        "6": bench["train_windows_per_s_m1_k6"], "6-nostill": bench["train_windows_per_s_m1_k6"],
        "12": bench["train_windows_per_s_m1_k12"], "20": bench["train_windows_per_s_m1_k20"]}
f2 = lambda v: "-" if v is None else f"{v:.3f}"
print("K side by side on hotel's loo test windows at R = 0 (M = 3 each, `--still-mode` for K > 1; `6, no still")
print("mode` is K = 6 without it, every mode's correction scaled by at least 0.5 m/s).")
print("Cost: one member's training epoch over the same 640 windows by `pedcast bench --part train`, relative to")
print("K = 1, and each trained model's seconds per epoch (validation included; the runs shared the machine's two")
print("cores with one to three others, so these are rough).")
print()
print("| scene | K | ADE / FDE | minADE20 / minFDE20 (paths) | (mode means) | nll | nll_mixture | MACE | epoch cost (bench) | s per epoch (trained) |")
print("|---|---|---|---|---|---|---|---|---|---|")
for s in ["hotel"]:
    for k in ["1", "3", "6", "6-nostill", "12", "20"]:
        p = f"{tmp}/k{k}-{s}-0.json"
        if not os.path.exists(p):
            continue
        r = json.load(open(p))[0]
        model = f"data/models/shipped/loo-{s}-ensemble.json" if k == "20" else f"data/models/experiments/loo-{s}-k{k}-ensemble.json"
        m = json.load(open(model))
        per_epoch = m["train_seconds"] / max(1, m["epochs_run"])
        modes = "-" if k == "1" else f"{f2(r['min_ade_modes'])} / {f2(r['min_fde_modes'])}"
        label = {"6-nostill": "6, no still mode", "6": "6 (shipped before)", "20": "20 (shipped)"}.get(k, k)
        print(f"| {s} | {label} | {f2(r['ade'])} / {f2(r['fde'])} | {f2(r['min_ade'])} / {f2(r['min_fde'])} | {modes} | "
              f"{f2(r['nll'])} | {f2(r['nll_mixture'])} | {f2(r['mace'])} | {rate['1'] / rate[k]:.2f} x | {per_epoch:.1f} |")
print()
print("Standing and moving on the same hotel windows (R = 0): the mean ADE over the windows whose K = 1 forecast")
print("ends within 0.6 m of the truth (mostly standing pedestrians) and over the rest.")
print()
print("| K | windows K = 1 ends within 0.6 m | the rest |")
print("|---|---|---|")
base = json.load(open(f"{tmp}/win-k1.json"))
slow = [i for i, r in enumerate(base) if r["fde"] < 0.6]
rest = [i for i, r in enumerate(base) if r["fde"] >= 0.6]
for k, label in [("1", "1"), ("6", "6"), ("6-nostill", "6, no still mode"), ("20", "20 (shipped)")]:
    p = f"{tmp}/win-k{k}.json"
    if not os.path.exists(p):
        continue
    rows = json.load(open(p))
    mean = lambda idx: sum(rows[i]["ade"] for i in idx) / len(idx)
    print(f"| {label} | {mean(slow):.3f} ({len(slow)} windows) | {mean(rest):.3f} ({len(rest)} windows) |")
PY
)
ptable=$(python3 - "$tmp" <<'PY'
import json, os, sys
tmp = sys.argv[1]
scenes = ["eth", "hotel", "univ", "zara1", "zara2"]
table3 = {"eth": (0.60, 1.11, 0.80, 2.23), "hotel": (0.40, 0.67, 0.88, 1.44), "zara1": (0.53, 0.97, 0.81, 1.82),
          "zara2": (0.56, 1.12, 0.87, 2.08), "univ": (0.25, 0.50, 0.93, 1.55)}  # the paper's Table III, ensemble
f2 = lambda v: "-" if v is None else f"{v:.3f}"
keys = ["ade", "fde", "picp_total", "mpiw", "nll", "nll_mixture", "mace"]
print("The paper's protocols at R = 5 % (ensembles of M = 5, each scene's own training split): the shipped one-mode")
print("ones (K = 1) against the same recipe at K = 6 (`--modes 6 --still-mode`), beside the paper's Table III")
print("(copied; ADE, FDE, PICP total, MPIW). PICP total is the moment ellipse's for K = 1, the mixture's")
print("highest-density region's for K = 6; MPIW is the moment ellipse's width.")
print()
print("| scene | protocol | K | " + " | ".join(keys) + " | minADE20 / minFDE20 |")
print("|" + "---|" * (len(keys) + 4))
means = {}
for s in scenes:
    for p in ["paper", "paper-windows"]:
        k1 = next((x for x in json.load(open(f"{tmp}/paper-k1-{p}.json")) if x["scene"] == s), None)
        path = f"{tmp}/paper-k6-{p}-{s}.json"
        k6 = json.load(open(path))[0] if os.path.exists(path) else None
        for k, r in [("1 (shipped)", k1), ("6", k6)]:
            if r is None:
                continue
            means.setdefault((p, k), []).append(r)
            print(f"| {s} | {p} | {k} | " + " | ".join(f2(r[x]) for x in keys) + f" | {f2(r['min_ade'])} / {f2(r['min_fde'])} |")
    a, b, c, d = table3[s]
    print(f"| {s} | paper's Table III (copied) | 1 | {a:.2f} | {b:.2f} | {c:.2f} | {d:.2f} | - | - | - | - |")
for (p, k), rs in means.items():
    if len(rs) == len(scenes):
        m = lambda x: sum(r[x] for r in rs) / len(rs)
        print(f"| **mean** | {p} | {k} | " + " | ".join(f2(m(x)) for x in keys) + f" | {f2(m('min_ade'))} / {f2(m('min_fde'))} |")
print(f"| **mean** | paper's Table III (copied) | 1 | " + " | ".join(f"{sum(v[i] for v in table3.values()) / 5:.2f}" for i in range(4)) + " | - | - | - | - |")
PY
)
echo "$table"
echo
echo "$ktable"
echo
echo "$ptable"
if $docs; then
  python3 - "$table" "$ktable" "$ptable" <<'PY'
import re, sys
for path, name, body, heading in [("docs/evaluation.md", "modes", sys.argv[1], "## Several futures"),
                                  ("docs/models.md", "modes-k", sys.argv[2], "## How many modes"),
                                  ("docs/models.md", "modes-paper", sys.argv[3], "## How many modes")]:
    text = open(path).read()
    begin, end = f"<!-- {name}:begin (made by scripts/modes-table.sh) -->", f"<!-- {name}:end -->"
    block = f"{begin}\n{body}\n{end}"
    if begin in text:
        text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip("\n") + f"\n\n{heading}\n\n" + block + "\n"
    open(path, "w").write(text)
PY
fi
