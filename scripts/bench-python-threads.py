#!/usr/bin/env python3
"""The Python package's forecasts on one and on two Python threads: the same windows
(zara1's test windows, repeated to 8,000) forecast by the shipped loo ensemble, once
on the main thread and once split in two halves on two threads, best of three runs
each; prints the wall times and their ratio (the speed-up that releasing the GIL
gives). A benchmark, not a test: on a busy machine the ratio falls.

    scripts/bench-python-threads.py [--docs]   # --docs: into docs/python.md (pythreads)

Run with the test venv's Python, the package installed (`pip install ./python`)."""
import os
import sys
import threading
import time

import numpy as np
import pedcast

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evaltools  # noqa: E402


def best_of(n, run):
    times = []
    for _ in range(n):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    w = pedcast.read_scene("zara1")
    z = np.ascontiguousarray(np.concatenate([w.measured(5.0)] * 8)[:8000])
    m = pedcast.load("loo-zara1-ensemble")
    halves = [z[: len(z) // 2], z[len(z) // 2 :]]

    def one():
        m.forecast(z, r_level=5.0)

    def two():
        threads = [threading.Thread(target=m.forecast, args=(h,), kwargs={"r_level": 5.0}) for h in halves]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    one()  # warm
    t1, t2 = best_of(3, one), best_of(3, two)
    cores = os.cpu_count()
    line = (
        f"{len(z)} windows, the loo-zara1 ensemble, best of three runs on this machine ({cores} cores): "
        f"one Python thread {t1:.2f} s, two threads (half each) {t2:.2f} s, a speed-up of {t1 / t2:.2f}x "
        f"(2.00x if the two ran fully side by side)."
    )
    evaltools.report(line, "pythreads", "scripts/bench-python-threads.py")


if __name__ == "__main__":
    main()
