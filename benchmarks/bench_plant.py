"""Benchmark of the fast plant kernel: ns per candidate-step, and a SIMD check of the asm.

    python benchmarks/bench_plant.py [--quick] [--asm]

Prints, for B = 8, 32, 256 lanes, the time of one ``plant_step`` (dt = 1 ms, substeps = 1) per
lane, measured inside an njit loop of steps (no Python dispatch per step), best of a few
repeats; then the vector instructions found in the compiled ``plant_step`` (zmm/ymm packed
multiplies/adds/FMAs vs scalar ones).  Uses ``Arm.rx60()``.
"""
import argparse
import re
import time
from collections import Counter

import numpy as np
import numba

from fo_robot_sim.model import Arm
from fo_robot_sim import plant as pl


@numba.njit(error_model='numpy')
def _run(q, dq, tau, P, dt, substeps, n):
    for _ in range(n):
        pl.plant_step(q, dq, tau, P, dt, substeps)


@numba.njit(error_model='numpy')
def _run_fd(q, dq, tau, P, ddq, n):
    for _ in range(n):
        pl.forward_dynamics_kernel(q, dq, tau, P, ddq)


def bench(P, B, steps, repeats=5, substeps=1):
    rng = np.random.default_rng(0)
    q0 = np.ascontiguousarray(rng.uniform(-1, 1, (3, B)))
    dq0 = np.ascontiguousarray(rng.uniform(-0.1, 0.1, (3, B)))
    D, c, g = pl.closed_form_terms(P, q0.T, np.zeros_like(q0.T))
    tau = np.ascontiguousarray(g.T)                   # gravity compensation: stays bounded
    best = np.inf
    for _ in range(repeats):
        q, dq = q0.copy(), dq0.copy()
        t = time.thread_time()
        _run(q, dq, tau, P, 1e-3, substeps, steps)
        best = min(best, time.thread_time() - t)
    ddq = np.empty_like(q0)
    best_fd = np.inf
    for _ in range(repeats):
        t = time.thread_time()
        _run_fd(q0, dq0, tau, P, ddq, steps)
        best_fd = min(best_fd, time.thread_time() - t)
    return best / (steps * B) * 1e9, best_fd / (steps * B) * 1e9


def asm_report(fn):
    asm = fn.inspect_asm(fn.signatures[0])
    ins = Counter()
    for line in asm.splitlines():
        m = re.match(r'\s+(v[a-z0-9]+)\s+(.*)', line)
        if not m:
            continue
        op, args = m.groups()
        if re.match(r'v(fn?m(add|sub)[0-9]*|mul|add|sub|div|sqrt|rndscale)[ps]d', op):
            width = 'zmm' if 'zmm' in args else 'ymm' if 'ymm' in args else 'xmm'
            kind = op[-2:]  # pd (packed) or sd (scalar)
            fam = re.sub(r'[0-9]+', '', op[1:-2])
            ins['%s %s %s' % (fam, kind, width if kind == 'pd' else '')] += 1
    return asm, ins


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--asm', action='store_true', help='dump the asm to plant_step.s')
    args = ap.parse_args()
    arm = Arm.rx60()
    P = pl.plant_params(arm)
    Pf = pl.plant_params(arm, friction=True)
    steps = 2000 if args.quick else 10000
    for B in (8, 32, 256):
        bench(P, B, 10, 1)    # compile / warm up
        s, f = bench(P, B, steps)
        sf, _ = bench(Pf, B, steps)
        print('B = %4d: plant_step %6.2f ns/lane-step (friction on: %6.2f), '
              'forward_dynamics_kernel %6.2f ns/lane' % (B, s, sf, f), flush=True)
    asm, ins = asm_report(pl.plant_step)
    print('plant_step FP instructions by family/kind/width (whole function, all paths):')
    for k, v in sorted(ins.items(), key=lambda kv: -kv[1]):
        print('   %-28s %d' % (k, v))
    print('llvm cpu: %s' % numba.config.CPU_NAME if numba.config.CPU_NAME else
          'llvm cpu: host (%s)' % __import__('llvmlite.binding', fromlist=['x']).get_host_cpu_name())
    if args.asm:
        with open('plant_step.s', 'w') as f:
            f.write(asm)


if __name__ == '__main__':
    main()
