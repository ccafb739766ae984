#!/usr/bin/env python3
"""GWO vs PSO vs the hybrid GWO-PSO on the standard test functions: median [IQR] over seeds.

Every optimiser gets the same budget, population * (iterations + 1) evaluations (default
30 x 101 = 3,030, the tuning protocol's). Prints, for each function x dim, the median and the
inter-quartile range of the final best cost over the seeds, and the hybrid's win counts.

    python benchmarks/bench_optimizers.py                   # 11 seeds, dims 10 30, plain + shifted
    python benchmarks/bench_optimizers.py --seeds 25 --no-shifted --json out.json

"shifted" rows use ``benchfuncs.shifted_instance`` (optimum moved by up to 40 % of the domain
width in every coordinate), which removes the advantage GWO's centre bias gives it on functions
whose optimum is the centre of the box (sphere, Rastrigin, Ackley).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

try:
    from fo_tuner import benchfuncs as bf
    from fo_tuner.optimizers import OPTIMIZERS, minimize
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src", "fo_tuner"))
    from fo_tuner import benchfuncs as bf
    from fo_tuner.optimizers import OPTIMIZERS, minimize


def problems(funcs, dims, with_shifted):
    for name in funcs:
        b = bf.get(name)
        for dim in dims:
            lo, hi = b.bounds(dim)
            yield f"{name}", dim, b.fn, lo, hi
            if with_shifted:
                fn, _ = bf.shifted_instance(b, dim)
                yield f"{name}-shifted", dim, fn, lo, hi


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=11, help="number of seeds (default 11)")
    ap.add_argument("--seed0", type=int, default=1000, help="first seed (default 1000)")
    ap.add_argument("--dims", type=int, nargs="+", default=[10, 30])
    ap.add_argument("--funcs", nargs="+", default=list(bf.BENCHMARKS))
    ap.add_argument("--optimizers", nargs="+", default=list(OPTIMIZERS))
    ap.add_argument("--population", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--no-shifted", action="store_true", help="only the standard (centred) functions")
    ap.add_argument("--json", help="write all final costs to this file")
    args = ap.parse_args(argv)

    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    budget = args.population * (args.iterations + 1)
    print(f"population {args.population}, iterations {args.iterations}: {budget} evaluations per run; "
          f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}); cells: median [q25, q75] of the final best cost")
    w = 30
    head = f"{'function':20s} {'dim':>3s} " + " ".join(f"{o:>{w}s}" for o in args.optimizers)
    print(head)
    print("-" * len(head))
    out = {}
    wins = {o: 0 for o in args.optimizers if o != "gwo-pso"}
    nprob = 0
    t0 = time.perf_counter()
    for name, dim, fn, lo, hi in problems(args.funcs, args.dims, not args.no_shifted):
        row = {}
        for o in args.optimizers:
            row[o] = np.array([minimize(fn, lo, hi, o, population=args.population,
                                        iterations=args.iterations, seed=s).fun for s in seeds])
        out[f"{name}/{dim}"] = {o: v.tolist() for o, v in row.items()}
        cells = []
        for o in args.optimizers:
            q25, med, q75 = np.percentile(row[o], [25, 50, 75])
            cells.append(f"{med:10.3g} [{q25:8.2g},{q75:8.2g}]")
        print(f"{name:20s} {dim:3d} " + " ".join(f"{c:>{w}s}" for c in cells), flush=True)
        if "gwo-pso" in row:
            nprob += 1
            for o in wins:
                wins[o] += int(np.median(row["gwo-pso"]) <= np.median(row[o]))
    if "gwo-pso" in args.optimizers and nprob:
        print("-" * len(head))
        for o, n in wins.items():
            print(f"gwo-pso median <= {o} median on {n}/{nprob} problems")
    print(f"({time.perf_counter() - t0:.1f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"seeds": seeds, "population": args.population,
                       "iterations": args.iterations, "final_best": out}, fh, indent=1)


if __name__ == "__main__":
    main()
