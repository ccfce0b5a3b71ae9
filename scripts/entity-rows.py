#!/usr/bin/env python3
"""Prints one entity of a pedcast recording as JSON, one object per row of the index
(timeline) given where the entity has data: {"index": seconds or sequence number,
COMPONENT: value, ...}, read with the Rerun 0.36 catalog API (a local server over the
file; needs rerun-sdk[datafusion]==0.36.3, which scripts/test.sh installs).

    python scripts/entity-rows.py recordings/turn.rrd /scene/playout/regions/total horizon
"""
import datetime
import json
import sys

import rerun as rr

path, entity, index = sys.argv[1], sys.argv[2], sys.argv[3]
with rr.server.Server(datasets={"recording": [path]}) as server:
    client = server.client()
    dataset = client.get_dataset("recording")
    table = dataset.reader(index=index).to_arrow_table()
columns = [c for c in table.column_names if c.startswith(entity + ":")]
if not columns:
    sys.exit(f"{path}: no entity {entity} on the {index} timeline")


def plain(v):
    if isinstance(v, datetime.timedelta):
        return v.total_seconds()
    if hasattr(v, "total_seconds"):
        return v.total_seconds()
    return v


rows = []
for r in table.to_pylist():
    if all(r[c] is None for c in columns):
        continue
    row = {"index": plain(r[index])}
    row.update({c[len(entity) + 1:]: r[c] for c in columns})
    rows.append(row)
print(json.dumps(rows))
