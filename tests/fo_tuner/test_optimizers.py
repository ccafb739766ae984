"""Tests for fo_tuner.optimizers (GWO, PSO, GWO-PSO) and fo_tuner.benchfuncs.

Budget in the benchmark tests: the tuning protocol's, population 30 x (100 + 1) = 3,030
evaluations per run, seeds 1000..1009 (the hybrid's constants were chosen on seeds 0..4 and a
different shift, so these seeds are held out).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fo_tuner import benchfuncs as bf
from fo_tuner.optimizers import (OPTIMIZERS, GWOPSO, Optimizer, dumps_state, load_state,
                                 loads_state, make_optimizer, minimize, save_state)

NAMES = tuple(OPTIMIZERS)
SEEDS = tuple(range(1000, 1010))
DIMS = (10, 30)
FUNCS = tuple(bf.BENCHMARKS)


def run(name, fn, lo, hi, seed, **kw):
    return minimize(fn, lo, hi, name, seed=seed, **kw)


# ----------------------------------------------------------------------------- benchfuncs
@pytest.mark.parametrize("fname", FUNCS)
def test_benchfuncs_known_optimum_and_shapes(fname):
    b = bf.get(fname)
    for d in (2, 10, 30):
        x = b.optimum(d)
        assert b(x).shape == (1,)
        assert abs(b(x)[0] - b.f_opt) < 1e-12
        lo, hi = b.bounds(d)
        X = np.random.default_rng(0).uniform(lo, hi, (7, d))
        f = b(X)
        assert f.shape == (7,) and np.all(f > b.f_opt)
        np.testing.assert_array_equal(f, [b(row)[0] for row in X])  # vectorised == row by row
        g, xs = bf.shifted_instance(b, d)
        assert abs(g(xs)[0] - b.f_opt) < 1e-12 and np.all((xs >= lo) & (xs <= hi))


def test_benchfuncs_reference_values():
    assert bf.sphere([[1.0, 2.0]])[0] == 5.0
    assert bf.rosenbrock([[0.0, 0.0]])[0] == 1.0
    assert bf.rastrigin([[1.0, 0.0]])[0] == pytest.approx(1.0)
    assert bf.ackley([[0.0] * 5])[0] == pytest.approx(0.0, abs=1e-15)


# ----------------------------------------------------------------------------- benchmark runs
@pytest.fixture(scope="module")
def results():
    """Final best cost per (optimiser, function, dim) over SEEDS at the 3,030-evaluation budget."""
    out = {}
    for fname in FUNCS:
        b = bf.get(fname)
        for d in DIMS:
            lo, hi = b.bounds(d)
            for name in NAMES:
                out[name, fname, d] = np.array([run(name, b.fn, lo, hi, s).fun for s in SEEDS])
    return out


# Thresholds on the median over the 10 seeds at 3,030 evaluations: measured median, then margin.
# "Optimum region": sphere/Ackley/Rastrigin near 0, Rosenbrock in its curved valley (f ~ 7 / 29 at
# d = 10 / 30 from ~1e7 at start: the valley floor, not yet x = 1). PSO with the 0.9 -> 0.4
# schedule is still exploring at this budget in 30-D (its rows are far from the optimum; see
# test_pso_reaches_optimum_with_larger_budget).
#            (name, func): (threshold d=10, threshold d=30)       measured medians d=10 | d=30
THRESHOLDS = {
    ("gwo", "sphere"): (1e-8, 0.05),            # 2.3e-11 | 2.4e-3
    ("gwo", "rosenbrock"): (9.0, 35.0),         # 7.18    | 29.1
    ("gwo", "rastrigin"): (20.0, 100.0),        # 7.76    | 42.7
    ("gwo", "ackley"): (1e-4, 0.1),             # 2.7e-6  | 0.013
    ("pso", "sphere"): (3.0, 1500.0),           # 0.40    | 419
    ("pso", "rosenbrock"): (500.0, 2e5),        # 78.5    | 4.4e4
    ("pso", "rastrigin"): (30.0, 200.0),        # 10.9    | 142
    ("pso", "ackley"): (2.5, 9.0),              # 0.55    | 6.1
    ("gwo-pso", "sphere"): (1e-10, 1e-3),       # 4.0e-16 | 4.4e-5
    ("gwo-pso", "rosenbrock"): (9.0, 35.0),     # 7.10    | 28.7
    ("gwo-pso", "rastrigin"): (20.0, 80.0),     # 7.40    | 35.6
    ("gwo-pso", "ackley"): (1e-5, 0.02),        # 1.9e-8  | 1.5e-3
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("fname", FUNCS)
def test_reaches_optimum_region(results, name, fname):
    for d, thr in zip(DIMS, THRESHOLDS[name, fname]):
        med = np.median(results[name, fname, d])
        assert med < thr, f"{name} on {fname}-{d}: median {med:.3g} >= {thr:.3g}"


def test_pso_reaches_optimum_with_larger_budget():
    """PSO's 30-D rows above are a budget effect: at 30 x 1001 evaluations it gets to ~1e-4."""
    b = bf.get("sphere")
    lo, hi = b.bounds(30)
    r = run("pso", b.fn, lo, hi, SEEDS[0], iterations=1000)
    assert r.fun < 1e-2


def test_hybrid_not_worse_than_gwo_and_pso(results):
    """Hybrid vs plain GWO and PSO, equal evaluations (3,030), median over seeds 1000..1009.

    Measured medians (gwo-pso | gwo | pso):
        sphere-10      4.0e-16 | 2.3e-11 | 0.40        sphere-30      4.4e-5 | 2.4e-3 | 419
        rosenbrock-10  7.10    | 7.18    | 78.5        rosenbrock-30  28.7   | 29.1   | 4.4e4
        rastrigin-10   7.40    | 7.76    | 10.9        rastrigin-30   35.6   | 42.7   | 142
        ackley-10      1.9e-8  | 2.7e-6  | 0.55        ackley-30      1.5e-3 | 1.3e-2 | 6.1
    The hybrid's median is the lowest in all 8 cases, but on Rosenbrock and Rastrigin-10 it is
    within 5 % of GWO's (a tie at this seed count), so the per-case assertion allows a 10 % tie
    band, and the aggregate claim is the geometric mean over the 8 cases of the ratio of
    medians: measured 0.06 against GWO and ~1e-4 against PSO. (On these centred functions GWO's
    centre bias helps both GWO and the hybrid; see the shifted test below for the other side.)
    """
    ratios = {"gwo": [], "pso": []}
    for fname in FUNCS:
        for d in DIMS:
            h = np.median(results["gwo-pso", fname, d])
            for other in ratios:
                o = np.median(results[other, fname, d])
                assert h <= 1.1 * o, f"{fname}-{d}: gwo-pso {h:.3g} vs {other} {o:.3g}"
                ratios[other].append(h / o)
    gm = {k: float(np.exp(np.mean(np.log(v)))) for k, v in ratios.items()}
    assert gm["gwo"] < 0.3 and gm["pso"] < 0.01, gm


def test_hybrid_vs_gwo_on_shifted_functions():
    """Optimum moved off the centre (benchfuncs.shifted_instance, 30-D, 3,030 evaluations).

    Measured medians over seeds 1000..1009 (gwo-pso | gwo | pso):
        sphere 1.6e3 | 2.7e3 | 523;  rosenbrock 4.1e5 | 6.2e5 | 7.5e4;
        rastrigin 88.8 | 109 | 181;  ackley 8.26 | 11.4 | 6.23.
    Asserted: the hybrid beats GWO on every shifted function (ratios 0.60, 0.66, 0.81, 0.72;
    aggregate < 0.9). NOT asserted, because it is false: the hybrid is worse than plain PSO on the
    shifted sphere, Rosenbrock and Ackley at this budget (PSO's wider exploration pays off once
    the optimum is not at the centre); it is better only on the shifted Rastrigin. PSO is not run
    here to keep the test short; benchmarks/bench_optimizers.py prints all three.
    """
    ratios = []
    for fname in FUNCS:
        b = bf.get(fname)
        fn, _ = bf.shifted_instance(b, 30)
        lo, hi = b.bounds(30)
        h = np.median([run("gwo-pso", fn, lo, hi, s).fun for s in SEEDS])
        g = np.median([run("gwo", fn, lo, hi, s).fun for s in SEEDS])
        assert h < g, f"shifted {fname}: gwo-pso {h:.3g} vs gwo {g:.3g}"
        ratios.append(h / g)
    assert np.exp(np.mean(np.log(ratios))) < 0.9, ratios


# ----------------------------------------------------------------------------- protocol
LO = np.array([-3.0, 0.0, 1.0, -5.0, 2.0])
HI = np.array([2.0, 350.0, 300.0, 5.0, 2.0])  # last coordinate fixed (lower == upper)


def quad(X):
    X = np.atleast_2d(X)
    t = np.array([1.5, 340.0, 1.0, 0.3, 2.0])  # partly outside/on the bounds
    s = HI - LO + 1.0
    return np.sum(((X - t) / s) ** 2, axis=1)


def drive(opt, fn=quad, n=None):
    while not opt.done and (n is None or n > 0):
        opt.tell(fn(opt.ask()))
        n = None if n is None else n - 1
    return opt


@pytest.mark.parametrize("name", NAMES)
def test_budget_history_and_iteration_counting(name):
    opt = make_optimizer(name, LO, HI, population=12, iterations=15, seed=3)
    assert opt.iteration == 0 and not opt.done and opt.best_x is None
    opt.tell(quad(opt.ask()))
    assert opt.iteration == 0 and opt.evaluations == 12 and len(opt.history) == 1
    drive(opt)
    assert opt.done and opt.iteration == 15
    assert opt.evaluations == opt.budget == 12 * 16
    h = opt.history
    assert h.shape == (16,) and np.all(np.diff(h) <= 0)
    assert h[-1] == opt.best_f == quad(opt.best_x)[0]
    with pytest.raises(RuntimeError):
        opt.ask()


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_bit_identical_different_seed_differs(name):
    a = drive(make_optimizer(name, LO, HI, population=10, iterations=30, seed=42))
    b = drive(make_optimizer(name, LO, HI, population=10, iterations=30,
                             seed=np.random.default_rng(42)))
    c = drive(make_optimizer(name, LO, HI, population=10, iterations=30, seed=43))
    assert np.array_equal(a.history, b.history) and np.array_equal(a.best_x, b.best_x)
    assert np.array_equal(a.X, b.X)
    assert not np.array_equal(a.history, c.history)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("stop", [0, 1, 17, "pending"])
def test_state_roundtrip_resumes_bit_identically(name, stop, tmp_path):
    kw = dict(population=9, iterations=40)
    ref = drive(make_optimizer(name, LO, HI, seed=7, **kw))
    opt = make_optimizer(name, LO, HI, seed=7, **kw)
    if stop == "pending":  # checkpoint between ask and tell
        drive(opt, n=11)
        X = opt.ask()
    elif stop:
        drive(opt, n=stop)
    text = dumps_state(opt.state_dict())  # strict JSON (no NaN/Infinity literals)
    json.loads(text)
    # 1) through JSON text, into an optimiser built with another seed
    other = make_optimizer(name, LO, HI, seed=999, **kw).load_state_dict(loads_state(text))
    # 2) through a file and from_state
    save_state(tmp_path / "ck.json", opt.state_dict())
    other2 = Optimizer.from_state(load_state(tmp_path / "ck.json"))
    # 3) the original object, uninterrupted
    for o in (other, other2, opt):
        if stop == "pending":
            assert np.array_equal(o.ask(), X)
        drive(o)
        assert np.array_equal(o.history, ref.history)
        assert np.array_equal(o.best_x, ref.best_x) and o.best_f == ref.best_f
        assert np.array_equal(o.X, ref.X) and o.evaluations == ref.evaluations


def test_state_dict_with_nonfinite_values_is_strict_json():
    opt = make_optimizer("gwo-pso", LO, HI, population=6, iterations=5, seed=1)
    opt.ask()
    opt.tell([np.nan, np.inf, -np.inf, 1.0, 2.0, np.nan])
    st = json.loads(dumps_state(opt.state_dict()))
    back = make_optimizer("gwo-pso", LO, HI, population=6, iterations=5).load_state_dict(st)
    assert np.array_equal(back.f, opt.f) and np.isinf(back.f[0])


def test_load_state_rejects_a_different_configuration():
    st = drive(make_optimizer("gwo", LO, HI, population=6, iterations=5, seed=1), n=2).state_dict()
    with pytest.raises(ValueError):
        make_optimizer("pso", LO, HI, population=6, iterations=5).load_state_dict(st)
    with pytest.raises(ValueError):
        make_optimizer("gwo", LO, HI, population=7, iterations=5).load_state_dict(st)
    with pytest.raises(ValueError):
        make_optimizer("gwo", LO, HI + 1, population=6, iterations=5).load_state_dict(st)
    with pytest.raises(ValueError):
        make_optimizer("gwo", LO, HI, population=6, iterations=5, a_start=1.5).load_state_dict(st)


_KILLED_RUN = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from fo_tuner import benchfuncs as bf
    from fo_tuner.optimizers import make_optimizer, save_state
    path, kill_at = sys.argv[1], int(sys.argv[2])
    b = bf.get("rastrigin"); lo, hi = b.bounds(6)
    opt = make_optimizer("gwo-pso", lo, hi, population=11, iterations=50, seed=2024)
    while not opt.done:
        opt.tell(b.fn(opt.ask()))
        save_state(path, opt.state_dict())
        if opt.iteration == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
""")


def test_resume_after_sigkill_equals_uninterrupted(tmp_path):
    ck = tmp_path / "ck.json"
    env = dict(os.environ)
    src = os.path.join(os.path.dirname(__file__), "..", "..", "src", "fo_tuner")
    env["PYTHONPATH"] = os.path.abspath(src) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(ck), "23"], env=env,
                       capture_output=True, timeout=60)
    assert p.returncode == -signal.SIGKILL, p.stderr.decode()
    opt = Optimizer.from_state(load_state(ck))
    assert opt.iteration == 23
    b = bf.get("rastrigin")
    lo, hi = b.bounds(6)
    drive(opt, b.fn)
    ref = minimize(b.fn, lo, hi, "gwo-pso", population=11, iterations=50, seed=2024)
    assert np.array_equal(opt.history, ref.history) and np.array_equal(opt.best_x, ref.x)


@pytest.mark.parametrize("name", NAMES)
def test_bounds_respected(name):
    opt = make_optimizer(name, LO, HI, population=15, iterations=60, seed=5)
    hit_bound = False
    while not opt.done:
        X = opt.ask()
        assert X.shape == (15, 5)
        assert np.all(X >= LO) and np.all(X <= HI)
        assert np.all(X[:, 4] == 2.0)
        hit_bound |= bool(np.any(X[:, 1] == 350.0))
        opt.tell(quad(X) * 1e3)
    assert np.all(opt.best_x >= LO) and np.all(opt.best_x <= HI)
    # the optimum is at t = 340 inside, the box edge 350 is reachable by clipping
    assert abs(opt.best_x[1] - 340.0) < 20.0


@pytest.mark.parametrize("name", NAMES)
def test_optimum_outside_box_ends_on_the_bound(name):
    lo, hi = np.zeros(4), np.ones(4)
    r = minimize(lambda X: bf.sphere(X - 3.0), lo, hi, name, population=10, iterations=60, seed=1)
    np.testing.assert_allclose(r.x, 1.0, atol=1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_nonfinite_costs_never_lead_and_never_crash(name):
    rng = np.random.default_rng(0)
    opt = make_optimizer(name, LO, HI, population=12, iterations=40, seed=11)
    X = opt.ask()
    opt.tell(np.full(12, np.nan))  # nothing finite at all
    assert opt.best_x is None and opt.best_f == np.inf and opt.history[0] == np.inf
    bad_points = []
    while not opt.done:
        X = opt.ask()
        assert np.all(np.isfinite(X)) and np.all(X >= LO) and np.all(X <= HI)
        f = quad(X)
        bad = rng.random(12) < 0.3
        f[bad] = rng.choice([np.nan, np.inf, -np.inf], size=bad.sum())
        bad_points.append(X[bad])
        opt.tell(f)
        L, Lf = opt.leaders
        assert np.isfinite(opt.best_f) and opt.best_f == Lf[0]
        assert np.all(Lf[np.isfinite(Lf)] >= 0)  # -inf never became a leader
    bad_points = np.concatenate(bad_points)
    assert not np.any(np.all(bad_points == opt.best_x, axis=1))
    assert opt.best_f == pytest.approx(quad(opt.best_x)[0])
    assert np.all(np.diff(opt.history[1:]) <= 0)


def test_all_nan_run_does_not_crash():
    r = minimize(lambda X: np.full(len(X), np.nan), LO, HI, "gwo-pso", population=5,
                 iterations=4, seed=0)
    assert r.x is None and r.fun == np.inf and r.nfev == 25


def test_ask_is_idempotent_and_tell_is_checked():
    opt = make_optimizer("gwo-pso", LO, HI, population=6, iterations=3, seed=0)
    with pytest.raises(RuntimeError):
        opt.tell(np.zeros(6))
    X = opt.ask()
    assert np.array_equal(opt.ask(), X)
    X[:] = 0.0  # ask returns a copy
    assert not np.array_equal(opt.ask(), X)
    with pytest.raises(ValueError):
        opt.tell(np.zeros(5))


def test_configuration_errors():
    with pytest.raises(ValueError):
        make_optimizer("de", LO, HI)
    with pytest.raises(TypeError):
        make_optimizer("gwo", LO, HI, w_start=0.9)  # a PSO constant given to GWO
    with pytest.raises(ValueError):
        make_optimizer("pso", HI, LO)
    with pytest.raises(ValueError):
        make_optimizer("pso", LO, LO + np.inf)
    with pytest.raises(ValueError):
        make_optimizer("gwo-pso", LO, HI, social="everyone")
    assert make_optimizer("hybrid", LO, HI).name == "gwo-pso"


# ----------------------------------------------------------------------------- the updates
def test_gwo_move_with_a_zero_is_the_leaders_centroid():
    """Eqs. 27-28 with A = 0: every wolf goes to (alpha + beta + delta) / 3."""
    opt = make_optimizer("gwo", LO, HI, population=8, iterations=5, seed=0, a_start=0.0, a_end=0.0)
    opt.tell(quad(opt.ask()))
    L, _ = opt.leaders
    X = opt.ask()
    np.testing.assert_array_equal(X, np.broadcast_to((L[0] + L[1] + L[2]) / 3.0, X.shape))


def test_hybrid_without_pso_terms_takes_the_gwo_step():
    """With w = c1 = c2 = 0 the hybrid's first move is exactly GWO's (same seed, same draws)."""
    g = make_optimizer("gwo", LO, HI, population=8, iterations=5, seed=3)
    h = make_optimizer("gwo-pso", LO, HI, population=8, iterations=5, seed=3,
                       w_start=0.0, w_end=0.0, c1=0.0, c2=0.0)
    for o in (g, h):
        o.tell(quad(o.ask()))
    np.testing.assert_array_equal(g.ask(), h.ask())


def test_hybrid_update_matches_its_documented_formula():
    """X(k+1) = clip(Y + V), V = clamp(w V + c1 r1 (P - X) + c2 r2 (alpha - X)), replayed by hand."""
    lo, hi = -np.ones(3) * 10, np.ones(3) * 10
    h = make_optimizer("gwo-pso", lo, hi, population=5, iterations=10, seed=8)
    fn = bf.sphere
    for _ in range(3):
        h.tell(fn(h.ask()))
    c = h.constants
    k = h.iteration
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = h.rng.bit_generator.state
    X, P, V, L = h.X.copy(), h.P.copy(), h.V.copy(), h.L.copy()
    a = c["a_start"] + (c["a_end"] - c["a_start"]) * k / 10
    w = c["w_start"] + (c["w_end"] - c["w_start"]) * k / 10
    r = rng.random((2, 3, 5, 3))
    Xj = [L[j] - a * (2 * r[0, j] - 1) * np.abs(2 * r[1, j] * L[j] - X) for j in range(3)]
    Y = np.clip((Xj[0] + Xj[1] + Xj[2]) / 3, lo, hi)
    r2 = rng.random((2, 5, 3))
    vmax = c["vmax_frac"] * (hi - lo)
    Vn = np.clip(w * V + c["c1"] * r2[0] * (P - X) + c["c2"] * r2[1] * (L[0] - X), -vmax, vmax)
    expect = np.clip(Y + Vn, lo, hi)
    np.testing.assert_allclose(h.ask(), expect, rtol=0, atol=1e-12)


def test_pso_without_attractors_or_inertia_does_not_move():
    opt = make_optimizer("pso", LO, HI, population=7, iterations=4, seed=0,
                         w_start=0.0, w_end=0.0, c1=0.0, c2=0.0)
    X0 = opt.ask()
    opt.tell(quad(X0))
    np.testing.assert_array_equal(opt.ask(), X0)


def test_minimize_callback_and_init():
    seen = []
    x0 = np.array([1.5, 340.0, 1.0, 0.3, 2.0])
    r = minimize(quad, LO, HI, "gwo", population=6, iterations=50, seed=0, init=x0,
                 callback=lambda o: seen.append(o.iteration) or o.iteration >= 3)
    assert seen == [0, 1, 2, 3] and r.nit == 3 and r.nfev == 24
    assert r.fun == 0.0 and np.array_equal(r.x, x0)


def test_hybrid_options_run():
    for kw in ({"social": "leaders"}, {"pso_at": "gwo"}):
        r = minimize(quad, LO, HI, "gwo-pso", population=8, iterations=20, seed=0, **kw)
        assert np.isfinite(r.fun) and r.optimizer.constants[next(iter(kw))] == next(iter(kw.values()))
    assert isinstance(make_optimizer("gwo-pso", LO, HI), GWOPSO)


@pytest.mark.parametrize("name", ["gwo-pso", "gwo", "pso"])
def test_prune_thresholds_are_exact(name):
    """Telling any value >= prune_thresholds() instead of a candidate's true cost leaves every
    later ask, the leaders, personal bests, history and RNG bit-identical (only opt.f differs)."""
    rng = np.random.default_rng(5)
    lo, hi = -np.ones(6) * 3, np.ones(6) * 3

    def fun(X):
        return np.sum(X * X, axis=1) + np.sum(np.cos(3 * X), axis=1)

    a = make_optimizer(name, lo, hi, population=12, iterations=15, seed=2)
    b = make_optimizer(name, lo, hi, population=12, iterations=15, seed=2)
    replaced = 0
    while not a.done:
        Xa, Xb = a.ask(), b.ask()
        assert np.array_equal(Xa, Xb)
        thr = b.prune_thresholds()
        assert thr.shape == (12,)
        f = fun(Xa)
        a.tell(f)
        cut = f >= thr
        replaced += int(cut.sum())
        fb = np.where(cut, np.maximum(thr, f - rng.random(12) * (f - thr)), f)   # in [thr, f]
        b.tell(fb)
    assert replaced > 30
    sa, sb = a.state_dict(), b.state_dict()
    for key in sa["arrays"]:
        if key != "f":
            assert sa["arrays"][key] == sb["arrays"][key], key
    for key in ("history", "rng", "iteration", "evaluations"):
        assert sa[key] == sb[key], key
    # the initial population is never pruned; prune_thresholds needs a pending ask
    c = make_optimizer(name, lo, hi, population=4, iterations=2, seed=0)
    with pytest.raises(RuntimeError):
        c.prune_thresholds()
    c.ask()
    assert np.isinf(c.prune_thresholds()).all()
