"""Which thread runs which ``prange`` iteration: numba's schedule vs a shared work counter.

    python benchmarks/bench_schedule.py [--threads 2]

Six tasks, the first ten times as long as each of the others (a group of chunks whose lanes
live long next to groups whose lanes diverge or are pruned early). With numba's own schedule
(default, and under ``numba.parallel_chunksize(1)``) each thread gets one contiguous block of
the iterations, whatever the threading layer: thread 0 runs the long task and two short ones
while the other threads idle after theirs. With the engine's schedule (one worker a thread,
each taking the next task from ``fastmath.fetch_add`` when free) the long task's thread runs
only that one. Prints the thread of each task and the wall time of each schedule.
"""
import argparse
import os
import sys
import time

sys.path[:0] = [os.path.join(os.path.dirname(__file__), "..", "src", p)
                for p in ("fo_robot_sim", "fo_controllers", "fo_tuner")]

import numba  # noqa: E402
import numpy as np  # noqa: E402

from fo_robot_sim.fastmath import fetch_add  # noqa: E402


@numba.njit(inline="always")
def _work(n):
    s = 0.0
    for k in range(n):
        s += np.sin(k * 1e-3)
    return s


@numba.njit(parallel=True)
def numba_schedule(w, who, acc):
    for i in numba.prange(w.size):
        who[i] = numba.get_thread_id()
        acc[i] = _work(w[i])


@numba.njit(parallel=True)
def counter_schedule(w, who, acc, workers):
    nxt = np.zeros(8, np.int64)
    for _t in numba.prange(workers):
        i = fetch_add(nxt, 0, 1)
        while i < w.size:
            who[i] = numba.get_thread_id()
            acc[i] = _work(w[i])
            i = fetch_add(nxt, 0, 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--unit", type=int, default=2_000_000, help="sin() calls of a short task")
    a = ap.parse_args(argv)
    if a.threads:
        numba.set_num_threads(a.threads)
    T = numba.get_num_threads()
    w = np.array([10, 1, 1, 1, 1, 1], np.int64) * a.unit
    who = np.zeros(w.size, np.int64)
    acc = np.zeros(w.size)
    numba_schedule(w[:2] // a.unit, who[:2], acc[:2])
    counter_schedule(w[:2] // a.unit, who[:2], acc[:2], T)
    print(f"threading layer {numba.threading_layer()}, {T} threads; task lengths {(w // a.unit).tolist()}")
    runs = [("numba prange", lambda: numba_schedule(w, who, acc)),
            ("numba prange, parallel_chunksize(1)", None),
            ("shared counter (the engine's)", lambda: counter_schedule(w, who, acc, T))]
    for name, fn in runs:
        t0 = time.perf_counter()
        if fn is None:
            with numba.parallel_chunksize(1):
                numba_schedule(w, who, acc)
        else:
            fn()
        wall = time.perf_counter() - t0
        print(f"  {name:38s} threads of the tasks {who.tolist()}  {wall * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
