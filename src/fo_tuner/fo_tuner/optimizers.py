"""GWO, PSO and the paper's hybrid GWO-PSO (Section 4.1, Eqs. 20-28, Fig. 8), ask/tell, checkpointable.

Plain numpy, vectorised across the swarm, no rclpy.

Usage
-----
::

    opt = make_optimizer("gwo-pso", lower, upper, population=30, iterations=100, seed=1)
    while not opt.done:
        X = opt.ask()                 # (population, dim), inside [lower, upper]
        opt.tell(cost(X))             # (population,) costs; NaN/inf allowed (treated as worst)
        save_state(path, opt.state_dict())          # checkpoint after every iteration
    opt.best_x, opt.best_f, opt.history

    # after a crash:  opt = Optimizer.from_state(load_state(path))  and continue the loop.

or ``minimize(fun, lower, upper, optimizer="gwo-pso", ...)`` with ``fun`` mapping the whole
``(population, dim)`` array to ``(population,)`` costs.

Budget
------
Every optimiser evaluates exactly one population per ``ask``/``tell`` round: the initial
population, then one per iteration, so a run costs ``population * (iterations + 1)`` evaluations
(30 x 101 = 3,030 episodes for the tuning protocol). ``opt.iteration`` counts completed iterations
(0 once the initial population has been told); ``opt.done`` is true after ``iterations`` of them.
``opt.history[j]`` is the best cost seen after the ``j``-th tell: ``history[0]`` is the initial
population's best, ``history[k]`` the best after iteration ``k``; it is non-increasing and has
``iterations + 1`` entries when done.

Schedules
---------
The move that produces iteration ``k + 1`` (``k = 0 .. T-1``, ``T = iterations``) uses the progress
``p = k / T`` in ``[0, 1)``: ``a = a_start + (a_end - a_start) p`` and
``w = w_start + (w_end - w_start) p``. So ``a`` goes linearly from 2 towards 0 and reaches
``2 / T`` at the last move (Mirjalili's ``a = 2 - l 2 / Max_iter``, ``l = 0 .. Max_iter-1``). The
end value itself is never used: with ``a = 0`` exactly the last GWO move would put every wolf on
the leaders' centroid and spend a whole population on one point.

Leaders (all three optimisers)
------------------------------
``alpha, beta, delta`` are the three best **distinct** positions evaluated so far (elitist, as in
Mirjalili's reference code, where a leader is only replaced by a better wolf). Ties keep the
incumbent. ``best_x``/``best_f`` are alpha's. For PSO, ``gbest`` is alpha.

Bounds
------
Positions are **clipped** to ``[lower, upper]`` after every move (not reflected: the tuned gains of
the paper sit close to their bounds, e.g. 333 of 350, and clipping can land exactly on a bound).
In PSO and the hybrid the velocity components of clipped coordinates are set to 0 (absorbing
walls), so a particle does not keep pushing against a wall. Bounds must be finite;
``lower == upper`` (a fixed coordinate) is allowed.

Non-finite costs
----------------
``tell`` maps every non-finite cost (NaN, +inf, -inf) to ``+inf``, the worst possible value. A
``+inf`` cost never enters the leaders, never becomes a personal best and never becomes
``best_f``/``best_x``; PSO's cognitive term is dropped for a particle that has no finite personal
best yet. If no finite cost has been seen at all (``best_f == inf``, ``best_x is None``), the next
``ask`` proposes a fresh uniform random population (and zero velocities): there is nothing to be
attracted to. If fewer than three distinct finite positions are known, the missing leaders are
copies of alpha.

Determinism and checkpoints
---------------------------
All randomness comes from one ``numpy.random.Generator`` (``seed`` is an int, a ``SeedSequence``,
``None`` or a ``Generator``, which the optimiser then owns). All draws happen in ``ask``, in a fixed
order and shape; ``tell`` is deterministic. ``ask`` is idempotent: a second ``ask`` before ``tell``
returns the same proposal. ``state_dict()`` captures everything (including a pending proposal and
``rng.bit_generator.state``) as **JSON-native** data (lists, ints, floats, strings; arrays as
``{"__ndarray__": [...], "dtype", "shape"}`` with non-finite values as the strings ``"inf"`` etc.,
so ``json.dumps(..., allow_nan=False)`` works and floats round-trip exactly). Loading it into an
optimiser built with the same name, bounds, population, iterations and constants (the seed does not
matter) continues bit-identically; ``Optimizer.from_state(state)`` builds that optimiser for you.
``save_state`` writes the JSON atomically (temporary file, fsync, ``os.replace``), so a run killed
with SIGKILL at any moment leaves either the previous or the new checkpoint. For an npz file store
the text: ``np.savez(f, state=dumps_state(st))``; ``load_state_dict`` also accepts the state with
its arrays already decoded to ``numpy`` arrays.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from .checkpoint import atomic_write_text, from_jsonable, to_jsonable

__all__ = [
    "OPTIMIZERS", "Optimizer", "GWO", "PSO", "GWOPSO", "make_optimizer", "minimize",
    "MinimizeResult", "save_state", "load_state", "dumps_state", "loads_state",
]

STATE_FORMAT = "fo_tuner.optimizers/1"
N_LEADERS = 3


# ----------------------------------------------------------------------------- JSON encoding
def _encode(obj: Any) -> Any:
    """Recursively turn numpy arrays/scalars into JSON-native, exactly round-tripping data
    (typed arrays, :func:`fo_tuner.checkpoint.to_jsonable`)."""
    return to_jsonable(obj, typed_arrays=True)


def _decode(obj: Any) -> Any:
    """Inverse of :func:`_encode` (raw arrays, e.g. from npz, pass through)."""
    return from_jsonable(obj, typed_arrays=True)


def dumps_state(state: dict) -> str:
    """Strict JSON text of a ``state_dict()`` (no NaN/Infinity literals)."""
    return json.dumps(state, allow_nan=False, separators=(",", ":"))


def loads_state(text: str) -> dict:
    return json.loads(text)


def save_state(path: str | os.PathLike, state: dict) -> None:
    """Write ``state`` as JSON atomically: a reader (or a resumed run) sees the old or the new file."""
    atomic_write_text(path, dumps_state(state), durable=True)


def load_state(path: str | os.PathLike) -> dict:
    with open(path) as fh:
        return loads_state(fh.read())


# ----------------------------------------------------------------------------- base class
def _make_rng(seed) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


class Optimizer:
    """Common ask/tell machinery, bounds, leaders, history and checkpoint state.

    Subclasses define ``name``, ``DEFAULTS`` (every tunable constant, documented there),
    ``_propose(k)`` (the move producing iteration ``k + 1``; all RNG draws) and may extend
    ``_commit``/``_state_arrays``.
    """

    name = "base"
    DEFAULTS: dict[str, Any] = {}
    _ARRAYS: tuple[str, ...] = ("X", "f", "L", "Lf")  # checkpointed arrays

    def __init__(self, lower, upper, population: int = 30, iterations: int = 100, seed=None,
                 init=None, **constants):
        lower = np.array(lower, dtype=np.float64).ravel()
        upper = np.array(upper, dtype=np.float64).ravel()
        if lower.shape != upper.shape or lower.size == 0:
            raise ValueError(f"lower/upper must be equal-length 1-D, got {lower.shape}, {upper.shape}")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ValueError("bounds must be finite")
        if np.any(lower > upper):
            raise ValueError("lower > upper in some coordinate")
        if int(population) != population or population < 1:
            raise ValueError(f"population must be a positive int, got {population!r}")
        if int(iterations) != iterations or iterations < 0:
            raise ValueError(f"iterations must be a non-negative int, got {iterations!r}")
        unknown = set(constants) - set(self.DEFAULTS)
        if unknown:
            raise TypeError(f"{self.name}: unknown constants {sorted(unknown)}; "
                            f"known: {sorted(self.DEFAULTS)}")
        self.lower, self.upper = lower, upper
        self.lower.setflags(write=False)
        self.upper.setflags(write=False)
        self.span = upper - lower
        self.dim = lower.size
        self.population = int(population)
        self.iterations = int(iterations)
        c = dict(self.DEFAULTS)
        c.update(constants)
        self.constants = self._check_constants(c)
        self.rng = _make_rng(seed)
        self._init = None
        if init is not None:
            x0 = np.array(init, dtype=np.float64)
            if x0.ndim == 1:
                x0 = x0[None, :]
            if x0.ndim != 2 or x0.shape[1] != self.dim or x0.shape[0] > self.population:
                raise ValueError(f"init must be (k <= population, dim), got {x0.shape}")
            if not np.all(np.isfinite(x0)):
                raise ValueError("init must be finite")
            self._init = np.clip(x0, lower, upper)
        # --- mutable state
        self._k = 0                 # completed iterations
        self._initialised = False   # initial population told
        self._pending: Optional[dict] = None
        self.evaluations = 0
        self._history: list[float] = []
        self.X = np.empty((0, self.dim))
        self.f = np.empty(0)
        self.L = np.zeros((N_LEADERS, self.dim))     # alpha, beta, delta
        self.Lf = np.full(N_LEADERS, np.inf)

    # ---------------------------------------------------------------- configuration
    def _check_constants(self, c: dict) -> dict:
        out = {}
        for k, v in c.items():
            if isinstance(v, str):
                out[k] = v
            else:
                v = float(v)
                if not np.isfinite(v):
                    raise ValueError(f"constant {k} must be finite")
                out[k] = v
        return out

    # ---------------------------------------------------------------- public properties
    @property
    def iteration(self) -> int:
        return self._k

    @property
    def done(self) -> bool:
        return self._initialised and self._k >= self.iterations

    @property
    def best_f(self) -> float:
        return float(self.Lf[0])

    @property
    def best_x(self) -> Optional[np.ndarray]:
        return self.L[0].copy() if np.isfinite(self.Lf[0]) else None

    @property
    def leaders(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (3, dim), costs (3,)) of alpha, beta, delta; missing ones have cost inf."""
        return self.L.copy(), self.Lf.copy()

    @property
    def history(self) -> np.ndarray:
        return np.array(self._history, dtype=np.float64)

    @property
    def budget(self) -> int:
        """Total evaluations of a complete run: population * (iterations + 1)."""
        return self.population * (self.iterations + 1)

    # ---------------------------------------------------------------- ask / tell
    def ask(self) -> np.ndarray:
        if self.done:
            raise RuntimeError(f"{self.name}: done ({self.iterations} iterations); no more asks")
        if self._pending is None:
            if not self._initialised:
                self._pending = self._initial()
            elif not np.isfinite(self.Lf[0]):
                self._pending = self._restart()
            else:
                self._pending = self._propose(self._k)
        return self._pending["X"].copy()

    def tell(self, costs) -> None:
        if self._pending is None:
            raise RuntimeError(f"{self.name}: tell() without a preceding ask()")
        f = np.array(costs, dtype=np.float64).ravel()
        if f.size != self.population:
            raise ValueError(f"expected {self.population} costs, got {f.size}")
        f[~np.isfinite(f)] = np.inf
        prop, self._pending = self._pending, None
        self._commit(prop, f)
        self._update_leaders(prop["X"], f)
        if self._initialised:
            self._k += 1
        else:
            self._initialised = True
        self.evaluations += self.population
        self._history.append(float(self.Lf[0]))

    def prune_thresholds(self) -> np.ndarray:
        """(population,) costs from which on a candidate of the pending proposal cannot change
        this optimiser's state (exact early pruning; ``inf``: it may).

        ``tell`` uses a cost only in comparisons: a candidate enters the leaders only if its
        cost is ``< Lf[2]`` (the third leader, which a tell can only lower), and (PSO, hybrid)
        replaces its personal best only if ``< Pf[i]``. So a cost >= max(Pf[i], Lf[2]) changes
        nothing: an evaluator may stop such a candidate early and tell any value >= the
        threshold (e.g. the partial cost of a monotone objective), and every later ask, the
        leaders, personal bests, history and RNG stream are bit-identical. Only ``opt.f`` (the
        told costs, used by no move) then holds the lower bound. The initial population (and
        a restart) is never pruned. Call after :meth:`ask`."""
        if self._pending is None:
            raise RuntimeError(f"{self.name}: prune_thresholds() before ask()")
        if self._pending["kind"] == "init":
            return np.full(self.population, np.inf)
        return self._prune_bound()

    def _prune_bound(self) -> np.ndarray:
        return np.full(self.population, float(self.Lf[N_LEADERS - 1]))

    # ---------------------------------------------------------------- pieces
    def _uniform(self, n: int) -> np.ndarray:
        return self.lower + self.rng.random((n, self.dim)) * self.span

    def _initial(self) -> dict:
        X = self._uniform(self.population)
        if self._init is not None:
            X[: self._init.shape[0]] = self._init
        return {"kind": "init", "X": X}

    def _restart(self) -> dict:
        return {"kind": "init", "X": self._uniform(self.population)}

    def _propose(self, k: int) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _commit(self, prop: dict, f: np.ndarray) -> None:
        self.X = prop["X"]
        self.f = f

    def _progress(self, k: int) -> float:
        return k / self.iterations if self.iterations else 0.0

    def _sched(self, start: str, end: str, k: int) -> float:
        c = self.constants
        return c[start] + (c[end] - c[start]) * self._progress(k)

    def _clip(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip to the box; returns (clipped X, mask of clipped coordinates)."""
        Xc = np.minimum(np.maximum(X, self.lower), self.upper)
        return Xc, Xc != X

    def _update_leaders(self, X: np.ndarray, f: np.ndarray) -> None:
        """alpha, beta, delta := the 3 best distinct finite positions among the incumbents and X."""
        new = np.flatnonzero(f < self.Lf[N_LEADERS - 1])  # only these can enter (all inf -> none)
        if new.size == 0:
            return
        cx = np.concatenate([self.L, X[new]])
        cf = np.concatenate([self.Lf, f[new]])
        order = np.argsort(cf, kind="stable")  # incumbents first on ties
        keep: list[int] = []
        for i in order:
            if not np.isfinite(cf[i]):
                break
            if any(np.array_equal(cx[i], cx[j]) for j in keep):
                continue
            keep.append(int(i))
            if len(keep) == N_LEADERS:
                break
        L = np.empty_like(self.L)
        Lf = np.full(N_LEADERS, np.inf)
        L[: len(keep)] = cx[keep]
        Lf[: len(keep)] = cf[keep]
        L[len(keep):] = cx[keep[0]]  # missing leaders: copies of alpha (cost inf)
        self.L, self.Lf = L, Lf

    def _gwo_move(self, X: np.ndarray, a: float) -> np.ndarray:
        """Eqs. 24-28 for every wolf at once (unclipped result).

        For each leader j in (alpha, beta, delta), with r1, r2 ~ U[0, 1)^(pop, dim) fresh per
        leader: A_j = a (2 r1 - 1) (Eq. 24), C_j = 2 r2 (Eq. 25), D_j = |C_j X_j* - X| (Eq. 26),
        X_j = X_j* - A_j D_j (Eq. 27); X(k+1) = (X_1 + X_2 + X_3) / 3 (Eq. 28)."""
        r = self.rng.random((2, N_LEADERS) + X.shape)
        Ld = self.L[:, None, :]
        # X_j = L_j - a (2 r1 - 1) |2 r2 L_j - X|, in place on the random buffers
        A = r[0]
        A *= 2.0 * a
        A -= a
        D = r[1]
        D *= 2.0
        D *= Ld
        D -= X
        np.abs(D, out=D)
        D *= A
        np.subtract(Ld, D, out=D)
        return (D[0] + D[1] + D[2]) / 3.0

    # ---------------------------------------------------------------- checkpoints
    def _config(self) -> dict:
        return {
            "name": self.name,
            "dim": self.dim,
            "population": self.population,
            "iterations": self.iterations,
            "lower": self.lower.copy(),
            "upper": self.upper.copy(),
            "constants": dict(self.constants),
            "init": None if self._init is None else self._init.copy(),
        }

    def state_dict(self) -> dict:
        """Complete, JSON-native snapshot (see module docstring). Safe to call at any point."""
        st = {
            "format": STATE_FORMAT,
            "config": self._config(),
            "iteration": self._k,
            "initialised": self._initialised,
            "evaluations": self.evaluations,
            "history": np.array(self._history, dtype=np.float64),
            "arrays": {k: np.array(getattr(self, k)) for k in self._ARRAYS},
            "pending": None if self._pending is None else dict(self._pending),
            "rng": self.rng.bit_generator.state,
        }
        return _encode(st)

    def load_state_dict(self, state: dict) -> "Optimizer":
        """Restore a ``state_dict()`` (possibly through JSON). Returns self."""
        st = _decode(state)
        if st.get("format") != STATE_FORMAT:
            raise ValueError(f"not an optimiser state (format {st.get('format')!r})")
        cfg = st["config"]
        mine = self._config()
        for key in ("name", "dim", "population", "iterations"):
            if cfg[key] != mine[key]:
                raise ValueError(f"state has {key}={cfg[key]!r}, this optimiser {mine[key]!r}")
        for key in ("lower", "upper"):
            if not np.array_equal(np.asarray(cfg[key], dtype=np.float64), mine[key]):
                raise ValueError(f"state's {key} bounds differ from this optimiser's")
        if self._check_constants(dict(cfg["constants"])) != mine["constants"]:
            raise ValueError(f"state's constants {cfg['constants']} differ from "
                             f"this optimiser's {mine['constants']}")
        self._init = None if cfg.get("init") is None else np.asarray(cfg["init"], dtype=np.float64)
        self._k = int(st["iteration"])
        self._initialised = bool(st["initialised"])
        self.evaluations = int(st["evaluations"])
        self._history = [float(v) for v in np.asarray(st["history"], dtype=np.float64)]
        for k in self._ARRAYS:
            setattr(self, k, np.array(st["arrays"][k], dtype=np.float64))
        p = st["pending"]
        if p is None:
            self._pending = None
        else:
            self._pending = {k: (v if isinstance(v, str) else np.array(v, dtype=np.float64))
                             for k, v in p.items()}
        rs = st["rng"]
        bg_name = rs["bit_generator"]
        if type(self.rng.bit_generator).__name__ != bg_name:
            self.rng = np.random.Generator(getattr(np.random, bg_name)())
        self.rng.bit_generator.state = rs
        return self

    @classmethod
    def from_state(cls, state: dict) -> "Optimizer":
        """Build the optimiser a ``state_dict()`` came from and load it."""
        st = _decode(state)
        cfg = st["config"]
        opt = make_optimizer(cfg["name"], cfg["lower"], cfg["upper"],
                             population=cfg["population"], iterations=cfg["iterations"],
                             seed=0, init=cfg.get("init"), **cfg["constants"])
        return opt.load_state_dict(state)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(dim={self.dim}, population={self.population}, "
                f"iteration={self._k}/{self.iterations}, best_f={self.best_f:.6g})")


# ----------------------------------------------------------------------------- GWO
class GWO(Optimizer):
    """Grey Wolf Optimizer (Mirjalili et al. 2014; paper Eqs. 22-28).

    Constants:
      ``a_start = 2.0``, ``a_end = 0.0``: the linear schedule of ``a`` (Eq. 24), see module doc.
    Every wolf moves by Eqs. 26-28 towards alpha, beta, delta (the 3 best distinct positions seen
    so far); the result is clipped to the box; then the population is evaluated once.
    """

    name = "gwo"
    DEFAULTS = {"a_start": 2.0, "a_end": 0.0}

    def _propose(self, k: int) -> dict:
        a = self._sched("a_start", "a_end", k)
        X, _ = self._clip(self._gwo_move(self.X, a))
        return {"kind": "move", "X": X}


# ----------------------------------------------------------------------------- PSO
class _VelocityMixin:
    """Velocity/personal-best state shared by PSO and the hybrid."""

    _ARRAYS = Optimizer._ARRAYS + ("V", "P", "Pf")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.V = np.empty((0, self.dim))   # velocities
        self.P = np.empty((0, self.dim))   # personal best positions
        self.Pf = np.empty(0)              # personal best costs

    def _prune_bound(self) -> np.ndarray:
        # a personal best is replaced only by a strictly lower cost: max(pbest, third leader)
        return np.maximum(self.Pf, float(self.Lf[N_LEADERS - 1]))

    def _vmax(self) -> np.ndarray:
        return self.constants["vmax_frac"] * self.span

    def _commit(self, prop: dict, f: np.ndarray) -> None:
        X = prop["X"]
        if prop["kind"] == "init":
            self.V = np.zeros_like(X)
            self.P = X.copy()
            self.Pf = f.copy()
        else:
            self.V = prop["V"]
            better = f < self.Pf
            self.P = np.where(better[:, None], X, self.P)
            self.Pf = np.where(better, f, self.Pf)
        self.X = X
        self.f = f

    def _pso_velocity(self, X: np.ndarray, w: float, G: np.ndarray) -> np.ndarray:
        """Eq. 20 with the velocity clamp: v = w v + c1 r1 (P - X) + c2 r2 (G - X), |v| <= vmax.

        ``G`` broadcasts against X: (dim,) for one social attractor. The cognitive term is 0 for a
        particle with no finite personal best."""
        c = self.constants
        r = self.rng.random((2,) + X.shape)
        has_p = np.isfinite(self.Pf)[:, None]
        V = (w * self.V
             + np.where(has_p, c["c1"] * r[0] * (self.P - X), 0.0)
             + c["c2"] * r[1] * (G - X))
        vmax = self._vmax()
        return np.minimum(np.maximum(V, -vmax), vmax)

    def _pso_position(self, X: np.ndarray, V: np.ndarray) -> dict:
        """Eq. 21 and the absorbing walls: x += v, clip, zero the velocity of clipped coordinates."""
        Xn, hit = self._clip(X + V)
        V = np.where(hit, 0.0, V)
        return {"kind": "move", "X": Xn, "V": V}


class PSO(_VelocityMixin, Optimizer):
    """Particle swarm optimisation, inertia-weight form (Shi & Eberhart 1998; paper Eqs. 20-21).

    Constants:
      ``w_start = 0.9``, ``w_end = 0.4``: linear inertia weight xi of Eq. 20 (Shi & Eberhart's
      0.9 -> 0.4), see the module doc for the schedule;
      ``c1 = 2.0``, ``c2 = 2.0``: the learning factors phi_1, phi_2 of Eq. 20;
      ``vmax_frac = 0.2``: velocity clamp ``|v_d| <= vmax_frac * (upper_d - lower_d)`` (the clamp
      is what keeps w = 0.9, phi = 2 from diverging early on).
    Initial velocities are 0; r1, r2 are fresh U[0, 1) per particle and coordinate; gbest is alpha
    (best position seen so far); pbest the particle's best evaluated position.
    """

    name = "pso"
    DEFAULTS = {"w_start": 0.9, "w_end": 0.4, "c1": 2.0, "c2": 2.0, "vmax_frac": 0.2}

    def _propose(self, k: int) -> dict:
        w = self._sched("w_start", "w_end", k)
        V = self._pso_velocity(self.X, w, self.L[0])
        return self._pso_position(self.X, V)


# ----------------------------------------------------------------------------- hybrid
class GWOPSO(_VelocityMixin, Optimizer):
    """The paper's hybrid GWO-PSO (Fig. 8), at one population evaluation per iteration.

    Fig. 8, per iteration: GWO moves every wolf; the three best agents are alpha, beta, delta;
    PSO runs with the best values found by GWO; PSO's positions go back to GWO. Evaluating the GWO
    positions and then the PSO positions would cost two populations per iteration; the budget
    rule is one. So the iteration ``k -> k + 1`` is one combined move, evaluated once::

        a = a(k), w = w(k)                                    # schedules, module doc
        Y = clip(GWO move of X(k) towards alpha, beta, delta)          # Eqs. 24-28
        V = clamp(w V + c1 r1 (P - X(k)) + c2 r2 (alpha - X(k)), vmax) # Eq. 20
        X(k+1) = clip(Y + V);  V := 0 where clipped                    # Eq. 21 from Y
        evaluate X(k+1) once; update P (personal bests) and alpha, beta, delta

    * "the three best": alpha, beta, delta are the three best distinct positions evaluated so far
      (the GWO positions Y are not evaluated, so the leaders are those of the latest evaluation).
    * "PSO using the best values found by GWO": PSO's best-known points are GWO's: gbest is alpha;
      pbest P_i is the best position agent i has itself evaluated (agents are wolves and
      particles at once, so a wolf's history is the particle's).
    * The PSO velocity (Eq. 20) is formed at the agent's last *evaluated* position X(k), where the
      memory terms (P - X, alpha - X) are measured against known costs, and the position update
      (Eq. 21) starts from GWO's position Y: PSO runs on the positions GWO produced. The PSO
      positions X(k+1) are the wolves of the next GWO move ("return to GWO").

    ``pso_at = "gwo"`` forms the Eq. 20 differences at Y instead (``P - Y``, ``alpha - Y``), the
    literal "PSO step from GWO's positions"; on the benchmark set of
    ``benchmarks/bench_optimizers.py`` it was clearly worse (it pulls the wolves back into the
    leaders' hull, losing diversity), so it is kept only for comparison.
    ``social = "leaders"`` replaces the single social term by one towards each leader,
    ``(c2 / 3) sum_j r_j (X_j* - X)`` (same expected pull, in the spirit of Singh & Singh 2017).

    Measured (``benchmarks/bench_optimizers.py``, 3,030 evaluations, medians over 10-11 seeds):
    the lowest median of the three on all 8 standard cases (sphere, Rosenbrock, Rastrigin, Ackley
    at d = 10, 30; ties with GWO within 5 % on Rosenbrock and Rastrigin-10); with the optimum
    shifted off the centre (30-D) better than GWO on all 4 functions but worse than plain PSO on
    the shifted sphere, Rosenbrock and Ackley (better only on Rastrigin).

    Constants (PSO ones chosen on the benchmark set, plain and shifted, seeds 0..4, i.e. not the
    tests' seeds: c1, c2 in {0.25, 0.5, 1}^2; w schedules 0.3->0, 0.5->0, 0.5->0.2, 0.5->0.5,
    0.7->0.2, 0.7->0.4, 0.9->0.4; vmax_frac in {0.05, 0.1, 0.2, 1}; differences between the better
    settings were within seed noise):
      ``a_start = 2.0``, ``a_end = 0.0``: GWO's ``a`` as in :class:`GWO`;
      ``w_start = 0.5``, ``w_end = 0.2``: PSO inertia weight schedule inside the hybrid;
      ``c1 = 0.5``, ``c2 = 0.5``: PSO learning factors inside the hybrid (the value Singh &
      Singh 2017 use; the plain-PSO phi = 2 on top of the GWO move overshoots and diverges to
      the walls);
      ``vmax_frac = 0.1``: velocity clamp as a fraction of the box width;
      ``pso_at = "evaluated"``, ``social = "alpha"``.
    """

    name = "gwo-pso"
    DEFAULTS = {"a_start": 2.0, "a_end": 0.0, "w_start": 0.5, "w_end": 0.2,
                "c1": 0.5, "c2": 0.5, "vmax_frac": 0.1, "pso_at": "evaluated", "social": "alpha"}

    def _check_constants(self, c: dict) -> dict:
        c = super()._check_constants(c)
        if c["social"] not in ("alpha", "leaders"):
            raise ValueError(f"social must be 'alpha' or 'leaders', got {c['social']!r}")
        if c["pso_at"] not in ("evaluated", "gwo"):
            raise ValueError(f"pso_at must be 'evaluated' or 'gwo', got {c['pso_at']!r}")
        return c

    def _propose(self, k: int) -> dict:
        a = self._sched("a_start", "a_end", k)
        w = self._sched("w_start", "w_end", k)
        Y, _ = self._clip(self._gwo_move(self.X, a))
        Z = self.X if self.constants["pso_at"] == "evaluated" else Y
        if self.constants["social"] == "alpha":
            V = self._pso_velocity(Z, w, self.L[0])
        else:
            V = self._pso_velocity_leaders(Z, w)
        return self._pso_position(Y, V)

    def _pso_velocity_leaders(self, X: np.ndarray, w: float) -> np.ndarray:
        c = self.constants
        r = self.rng.random((1 + N_LEADERS,) + X.shape)
        has_p = np.isfinite(self.Pf)[:, None]
        soc = (r[1] * (self.L[0] - X) + r[2] * (self.L[1] - X) + r[3] * (self.L[2] - X))
        V = (w * self.V + np.where(has_p, c["c1"] * r[0] * (self.P - X), 0.0)
             + (c["c2"] / N_LEADERS) * soc)
        vmax = self._vmax()
        return np.minimum(np.maximum(V, -vmax), vmax)


# ----------------------------------------------------------------------------- factory
OPTIMIZERS: dict[str, type[Optimizer]] = {"gwo": GWO, "pso": PSO, "gwo-pso": GWOPSO}
_ALIASES = {"gwopso": "gwo-pso", "gwo_pso": "gwo-pso", "hybrid": "gwo-pso"}


def make_optimizer(name: str, lower, upper, population: int = 30, iterations: int = 100,
                   seed=None, init=None, **constants) -> Optimizer:
    """``name`` in ('gwo', 'pso', 'gwo-pso'); ``constants`` override the class's ``DEFAULTS``.

    ``init``: optional (k <= population, dim) starting points that replace the first k rows of the
    uniform random initial population (clipped to the box)."""
    key = str(name).lower()
    key = _ALIASES.get(key, key)
    try:
        cls = OPTIMIZERS[key]
    except KeyError:
        raise ValueError(f"unknown optimizer {name!r}; choose from {tuple(OPTIMIZERS)}") from None
    return cls(lower, upper, population=population, iterations=iterations, seed=seed, init=init,
               **constants)


@dataclass
class MinimizeResult:
    x: Optional[np.ndarray]
    fun: float
    history: np.ndarray
    nfev: int
    nit: int
    optimizer: Optimizer = field(repr=False)


def minimize(fun: Callable[[np.ndarray], np.ndarray], lower, upper, optimizer: str = "gwo-pso",
             population: int = 30, iterations: int = 100, seed=None, init=None,
             callback: Optional[Callable[[Optimizer], Any]] = None, **constants) -> MinimizeResult:
    """Run an optimiser to completion on a swarm-vectorised ``fun((pop, dim)) -> (pop,)``.

    ``callback(opt)`` runs after every tell; a truthy return stops early."""
    opt = make_optimizer(optimizer, lower, upper, population=population, iterations=iterations,
                         seed=seed, init=init, **constants)
    while not opt.done:
        X = opt.ask()
        opt.tell(fun(X))
        if callback is not None and callback(opt):
            break
    return MinimizeResult(x=opt.best_x, fun=opt.best_f, history=opt.history,
                          nfev=opt.evaluations, nit=opt.iteration, optimizer=opt)
