#!/usr/bin/env python3
"""Reads a pedcast recording back as a dataframe with the Rerun 0.36 catalog API (a
local server over the file, `dataset.reader(index="window")`: one row per window) and
prints as JSON, per row, its window index, identity columns and ADE; with --group,
the windows and mean ADE per pedestrian instead. Needs rerun-sdk[datafusion]==0.36.3
(scripts/test.sh installs it in its venv).

    python scripts/query-recording.py recordings/hotel.rrd [--group]
"""
import json
import sys

import rerun as rr


def first(v):
    return v[0] if isinstance(v, list) and v else v


path = sys.argv[1]
with rr.server.Server(datasets={"recording": [path]}) as server:
    # Keep the client and the dataset alive while the lazy dataframe is read.
    client = server.client()
    dataset = client.get_dataset("recording")
    records = dataset.reader(index="window").to_arrow_table().to_pylist()
rows = []
for r in records:
    rows.append({
        "window": r["window"],
        "scene": first(r["/identity/scene:TextDocument:text"]),
        "pedestrian": first(r["/identity/pedestrian:TextDocument:text"]),
        "start_frame": first(r["/identity/start_frame:Scalars:scalars"]),
        "observed_speed": first(r["/identity/observed_speed:Scalars:scalars"]),
        "ade": first(r["/metrics/error/ade:Scalars:scalars"]),
    })
rows.sort(key=lambda r: r["window"])
if "--group" in sys.argv[2:]:
    groups = {}
    for r in rows:
        g = groups.setdefault(r["pedestrian"], {"windows": 0, "ade_sum": 0.0})
        g["windows"] += 1
        g["ade_sum"] += r["ade"]
    print(json.dumps({p: {"windows": g["windows"], "mean_ade": g["ade_sum"] / g["windows"]} for p, g in groups.items()}))
else:
    print(json.dumps(rows))
