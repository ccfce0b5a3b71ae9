#!/usr/bin/env python3
"""docs/scale.md's evaluation job on this machine: univ's test windows (the loo test split,
24,334 windows) in eight shards, each forecast by the shipped loo-univ ensemble and
evaluated by a Ray task (`ray.init(num_cpus=2)`), the accumulators merged; against one
process that forecasts all of them in one call (one thread) and evaluates them. Prints
the wall times (Ray's start apart) and checks that the two give the same metrics. A
benchmark, not a test: on a busy machine the figures move, and on one machine Ray can
only use its cores.

    scripts/bench-ray.py [--docs]   # --docs: into docs/scale.md (raybench)

Run with the test venv's Python, with ray and the package installed."""
import os
import sys
import time

import ray

import pedcast

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evaltools  # noqa: E402


def evaluate(model, windows):
    acc = pedcast.MetricsAccumulator()
    acc.add(model.forecast(windows), windows.future)
    return acc


def main():
    w = pedcast.read_scene("univ")
    model = pedcast.load("loo-univ-ensemble")
    n = len(w)
    shards = [w[i * n // 8 : (i + 1) * n // 8] for i in range(8)]

    start = time.perf_counter()
    alone = evaluate(model, w).result()
    one = time.perf_counter() - start

    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False)
    remote = ray.remote(evaluate)
    ray.get(remote.remote(model, w[:1]))  # the workers started and the model loaded
    started = time.perf_counter() - start
    start = time.perf_counter()
    total = pedcast.MetricsAccumulator()
    for acc in ray.get([remote.remote(model, s) for s in shards]):
        total.merge(acc)
    merged = total.result()
    job = time.perf_counter() - start
    ray.shutdown()

    same = all(abs(merged[k] - alone[k]) <= 1e-9 * max(1.0, abs(alone[k])) for k in ["ade", "fde", "nll", "mace"])
    if not same:
        sys.exit(f"the merged metrics differ from one process's: {merged} vs {alone}")
    line = (
        f"{n} windows of univ, the loo-univ ensemble, one run each on this machine ({os.cpu_count()} cores): "
        f"one process, one call on one thread, {one:.2f} s; Ray with 2 CPUs, 8 tasks, {job:.2f} s "
        f"({one / job:.2f}x; Ray's start and the workers' first model load, {started:.2f} s, apart). "
        f"The same ADE {merged['ade']:.4f}, NLL {merged['nll']:.4f} and MACE {merged['mace']:.4f} both ways."
    )
    evaltools.report(line, "raybench", "scripts/bench-ray.py")


if __name__ == "__main__":
    main()
