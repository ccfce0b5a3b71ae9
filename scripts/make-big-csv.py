#!/usr/bin/env python3
"""Writes a large user CSV for the large-input measurement: TRACKS pedestrians of
SAMPLES samples each at 0.4 s (default 1,000 x 1,000: about 25 MB, 981,000 windows),
walking at about 1.3 m/s with a slowly turning heading, seeded.

    python3 scripts/make-big-csv.py OUT.csv [TRACKS [SAMPLES]]
"""
import math
import random
import sys

out = sys.argv[1]
tracks = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
samples = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
rng = random.Random(7)
with open(out, "w") as f:
    f.write("id,t,x,y\n")
    for p in range(tracks):
        x, y = rng.uniform(-50, 50), rng.uniform(-50, 50)
        heading, speed = rng.uniform(0, 2 * math.pi), rng.uniform(0.9, 1.6)
        for k in range(samples):
            f.write(f"{p},{k * 0.4:.1f},{x:.3f},{y:.3f}\n")
            heading += rng.gauss(0, 0.05)
            x += 0.4 * speed * math.cos(heading)
            y += 0.4 * speed * math.sin(heading)
