#!/usr/bin/env python3
"""Turns a user CSV (columns id,t,x,y in any order, one row per sample) into a
`pedcast stream` input: one JSON line per sample time, with every agent seen then.

    python3 scripts/replay.py tracks.csv | pedcast stream --model ensemble --scene tracks
"""
import csv
import json
import sys
from collections import defaultdict

by_time = defaultdict(list)
with open(sys.argv[1], newline="") as f:
    for row in csv.DictReader(f):
        row = {k.strip().lower(): v.strip() for k, v in row.items()}
        by_time[float(row["t"])].append({"id": row["id"], "x": float(row["x"]), "y": float(row["y"])})
for t in sorted(by_time):
    print(json.dumps({"t": t, "agents": by_time[t]}))
