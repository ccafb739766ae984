"""ns per candidate-step of ``fo_controllers.laws.control_step`` per controller type.

The kernel is driven from an njit loop (as the tuner's swarm engine does), so the numbers are the
kernel's own cost without Python call overhead.  Usage::

    python benchmarks/bench_control.py [--steps 300] [--B 8 32] [--repeat 200]

Many short repeats, best taken: on a shared machine a long run mostly measures the other
processes (time slices of a few ms).
"""
from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from fo_controllers.laws import CONTROLLER_TYPES, candidate_bounds, control_step, new_state, pack_coef


# not cached: numba's cache does not notice changes in the callee (laws.py) and would keep
# running a stale inlined kernel
@numba.njit(error_model='numpy')
def _drive(e, de, coef, state, u, steps):
    acc = 0.0
    for _ in range(steps):
        control_step(e, de, coef, state, u)
        acc += u[0, 0]
        # keep the inputs bounded and changing a little (the kernel is linear: no data effects)
        for j in range(e.shape[0]):
            for b in range(e.shape[1]):
                e[j, b] = 0.999 * e[j, b]
    return acc


def bench(ctype, B, steps, repeat, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = candidate_bounds(ctype)
    params = lo + (hi - lo) * rng.random((B, lo.size))
    coef = pack_coef(ctype, params)
    state = new_state(coef)
    e = 1e-3 * rng.standard_normal((3, B))
    de = 1e-3 * rng.standard_normal((3, B))
    u = np.zeros((3, B))
    _drive(e, de, coef, state, u, 10)          # compile / warm
    best = np.inf
    for _ in range(repeat):
        state[...] = 0.0
        t0 = time.perf_counter_ns()
        _drive(e, de, coef, state, u, steps)
        best = min(best, time.perf_counter_ns() - t0)
    # the driver's own e-update loop is included (3 multiplies per lane, negligible)
    return best / (steps * B)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=300)
    ap.add_argument('--B', type=int, nargs='+', default=[8, 32])
    ap.add_argument('--repeat', type=int, default=200)
    a = ap.parse_args(argv)
    print(f'control_step, best of {a.repeat} x {a.steps} steps, numba {numba.__version__}')
    print(f'{"type":8s}' + ''.join(f'{"B=" + str(B):>12s}' for B in a.B) + '   (ns per candidate-step)')
    for ct in CONTROLLER_TYPES:
        row = [bench(ct, B, a.steps, a.repeat) for B in a.B]
        print(f'{ct:8s}' + ''.join(f'{r:12.2f}' for r in row))


if __name__ == '__main__':
    main()
