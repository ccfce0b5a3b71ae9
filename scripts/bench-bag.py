#!/usr/bin/env python3
"""Reading a robot log against reading a CSV of the same tracks: a ROS 2 bag that Python's
rosbags writes (10 minutes at 10 Hz, 20 people at a time, spencer TrackedPersons) and the
same samples as a CSV, each forecast by `pedcast forecast --model kf`; prints the wall
time and peak memory (max RSS, /usr/bin/time) of two runs each, the file sizes, and
checks that the two give the same lines. A benchmark, not a test.

    scripts/bench-bag.py [--docs]   # --docs: into docs/cli.md (bagbench)

Run with the test venv's Python (rosbags installed); PEDCAST_BIN names the binary
(default: the release build in the cargo target folder)."""
import math
import os
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(here, "..", "python", "tests"))
sys.path.insert(0, here)
import bags  # noqa: E402
import evaltools  # noqa: E402

target = os.environ.get("CARGO_TARGET_DIR", os.path.expanduser("~/.cache/pedcast-target"))
BIN = os.environ.get("PEDCAST_BIN", os.path.join(target, "release", "pedcast"))


def walkers():
    out = []
    for k in range(6000):
        ns = k * 100_000_000
        t = k / 10
        people = []
        for i in range(20):
            # Each walks 60 s, then another takes its place under a new id.
            u = (t + 3 * i) % 60
            pid = str(1000 * int((t + 3 * i) // 60) + i)
            people.append((pid, -30 + 1.2 * u + 0.3 * math.sin(0.4 * u + i), 2.0 * i + 0.5 * math.sin(0.1 * u)))
        out.append((bags.EPOCH + ns // 10**9, ns % 10**9, people))
    return out


def run(args, out):
    with open(out, "w") as f:
        p = subprocess.run(["/usr/bin/time", "-f", "%e %M", BIN, *args], stdout=f, stderr=subprocess.PIPE, text=True, check=True)
    seconds, kib = p.stderr.strip().splitlines()[-1].split()
    return float(seconds), int(kib) / 1024


def main():
    with tempfile.TemporaryDirectory() as tmp:
        messages = walkers()
        bag = bags.write_bag(os.path.join(tmp, "walk"), "spencer", messages)
        csv = os.path.join(tmp, "walk.csv")
        bags.write_csv(csv, messages)
        sizes = os.path.getsize(os.path.join(bag, "walk.mcap")) / 1e6, os.path.getsize(csv) / 1e6
        a, b = os.path.join(tmp, "a.jsonl"), os.path.join(tmp, "b.jsonl")
        mcap = [run(["forecast", "--model", "kf", "--mcap", str(bag)], a) for _ in range(2)]
        text = [run(["forecast", "--model", "kf", "--csv", csv], b) for _ in range(2)]
        same = open(a).read() == open(b).read()
        lines = sum(1 for _ in open(a))
    if not same:
        sys.exit("the bag's forecasts differ from the CSV's")
    fmt = lambda runs: ", ".join(f"{s:.2f} s / {m:.0f} MiB" for s, m in runs)  # noqa: E731
    line = (
        f"A bag of 6,000 TrackedPersons messages (10 minutes at 10 Hz, 20 people at a time; {sizes[0]:.1f} MB) "
        f"and the same samples as a CSV ({sizes[1]:.1f} MB), `pedcast forecast --model kf`, two runs each "
        f"on this machine (wall time / peak memory): the bag {fmt(mcap)}; the CSV {fmt(text)}. "
        f"Both write the same {lines} lines, byte for byte."
    )
    evaltools.report(line, "bagbench", "scripts/bench-bag.py")


if __name__ == "__main__":
    main()
