#!/usr/bin/env python3
"""Why the VRU `starting` windows are missed: where an all-scene ensemble's modes go for
a pedestrian who stands and then walks off, from `pedcast forecast` records.

    python3 scripts/starting-modes.py [MODEL_FILE ...]

For the shipped all-scene ensemble (and each MODEL_FILE), on VRU `starting` and
`waiting` at R = 5 %:
- the still mode's weight (mode 0 of each member, `--still-mode`), summed over the
  members: how much of the mixture says "stays";
- per `starting` window, the walking mode (a mode mean that ends over 1 m from the
  pedestrian) whose direction at 4.8 s is nearest the truth's: the angle between them,
  and its length against the truth's (both from the pedestrian's position at the first
  future step of the still mode);
- the share of `starting` windows whose truth ends over 2 m from every mode mean (all of
  the M x K, where eval's `miss_rate_modes` takes at most 20 that stand for them).
Medians over windows. Uses PEDCAST_BIN, else the release build (scripts/pedcast-bin.sh).
"""
import json
import math
import os
import subprocess
import sys

here = os.path.dirname(os.path.abspath(__file__))
bin_ = os.environ.get("PEDCAST_BIN") or subprocess.run(
    ["bash", "-c", f"source {here}/pedcast-bin.sh >/dev/null && echo $bin"], capture_output=True, text=True,
    check=True).stdout.strip()


def records(model_file, behaviour):
    cmd = [bin_, "forecast", "--model", "ensemble", "--source", "vru", "--scene", behaviour, "--r-level", "5"]
    if model_file:
        cmd += ["--model-file", model_file]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def median(v):
    v = sorted(v)
    return v[len(v) // 2] if v else float("nan")


def still_weight(r):
    k = r["modes_per_member"]
    return sum(m["weight"] for i, m in enumerate(r["modes"]) if i % k == 0)


def nearest_walking_mode(r):
    """(angle in degrees, length ratio) of the walking mode nearest the truth's direction."""
    t, o = r["truth"], r["modes"][0]["mean"][0]
    tv = (t[11][0] - o[0], t[11][1] - o[1])
    best = None
    for m in r["modes"]:
        e = m["mean"][11]
        v = (e[0] - o[0], e[1] - o[1])
        if math.hypot(*v) > 1.0:
            a = abs(math.degrees(math.atan2(tv[0] * v[1] - tv[1] * v[0], tv[0] * v[0] + tv[1] * v[1])))
            if best is None or a < best[0]:
                best = (a, math.hypot(*v) / math.hypot(*tv), math.hypot(*v), math.hypot(*tv))
    return best


print("| model | still weight, starting / waiting | nearest walking mode: angle (median) | within 20 deg | "
      "its length / the truth's (median) | m at 4.8 s: mode / truth (medians) | every mode mean misses (2 m) |")
print("|---|---|---|---|---|---|---|")
for f in [None] + sys.argv[1:]:
    starting, waiting = records(f, "starting"), records(f, "waiting")
    full = [r for r in starting if r.get("truth") and len(r["truth"]) == 12]
    near = [x for x in (nearest_walking_mode(r) for r in full) if x]
    miss = sum(min(math.hypot(r["truth"][11][0] - m["mean"][11][0], r["truth"][11][1] - m["mean"][11][1])
                   for m in r["modes"]) > 2.0 for r in full) / len(full)
    name = "all-ensemble (shipped)" if f is None else os.path.basename(f).removesuffix(".json")
    print(f"| {name} | {sum(map(still_weight, starting)) / len(starting):.3f} / "
          f"{sum(map(still_weight, waiting)) / len(waiting):.3f} | {median([x[0] for x in near]):.0f} deg | "
          f"{sum(x[0] <= 20 for x in near) / len(near):.2f} | {median([x[1] for x in near]):.2f} | "
          f"{median([x[2] for x in near]):.2f} / {median([x[3] for x in near]):.2f} | {miss:.3f} |")
