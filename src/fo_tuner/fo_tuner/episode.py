"""Closed-loop episodes: the plain path ``run_episode`` and the compiled swarm engine ``evaluate``.

One episode (docs/ARCHITECTURE.md, "Episode semantics") is the 1 ms closed loop of the plant
(``fo_robot_sim.plant.plant_step``) and one controller type (``fo_controllers.laws.control_step``)
over a reference trajectory, friction and the Eq. 31 disturbance switchable::

    q, dq = traj.q[0], traj.dq[0]
    for k in range(N):
        e, de = traj.q[k] - q, traj.dq[k] - dq
        u = control_step(e, de)
        alive &= isfinite(u)                       # a non-finite torque ends the lane at step k
        tau = u + d[k]
        accumulate metrics on (t_k, e, u) where alive
        plant_step(q, dq, tau)
        alive &= isfinite(q, dq) & (|dq| <= dq_limit)

A lane that is not alive is frozen: its sums stop, its cost becomes the finite penalty of
``fo_tuner.metrics`` (never NaN). Lanes whose controller coefficients or initial state are not
finite are dead from step 0 (penalty 2e6). Non-finite *parameters* given by a user are rejected
with ``ValueError`` before anything runs (:func:`validate_params`).

Both paths run the very same njit kernels on lanes-last buffers, so they agree bit for bit:

* :func:`run_episode`: a Python loop over time calling ``control_step`` and ``plant_step`` once per
  step for the whole batch (any B), metrics accumulated with numpy in the same order;
* :func:`evaluate`: one njit call (``parallel=True``) for a whole swarm; ``prange`` over chunks of
  W candidates (by default W = ``LANES = 8`` from :func:`chunk_lanes`; any W >= 1 as a
  run-time argument); each chunk copies its coefficients, controller state and plant state into
  contiguous ``(..., W)`` buffers and runs the full time loop on them. W = 8 runs a copy of the
  chunk loop specialised to that literal width (each lane loop one 512-bit vector, and
  ``control_step`` takes its unrolled fast path); other widths the general copy. One compiled
  signature serves every controller type and chunk width (the arrays differ only in size),
  ``cache=True``; chunks are scheduled dynamically (``numba.parallel_chunksize(1)``).
  Lanes are independent: a candidate's bits depend neither on B, W, nor its batch-mates.

Threads: ``evaluate`` uses numba's thread pool; call ``numba.set_num_threads`` (the tuner CLI does
it per process so that jobs x threads ~ cores).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import os
from dataclasses import dataclass, field
from typing import Optional

import numba
import numpy as np
from fo_controllers.laws import control_step
from fo_robot_sim.fastmath import data_ptr
from fo_robot_sim.plant import check_params, plant_step, plant_step_ptr

from . import metrics as _m

__all__ = [
    "LANES", "EpisodeSpec", "EpisodeData", "EpisodeResult", "episode_data",
    "validate_params", "controller_arrays", "run_episode", "evaluate", "evaluate_arrays",
    "make_objective", "default_speed_limits", "warmup", "engine_cached", "chunk_lanes",
    "result_from_sums",
]

#: The engine's default chunk width (8 doubles = one AVX-512 register; see :func:`chunk_lanes`).
LANES = 8

#: Nominal joint speed limits of the RX-60 (spec §1), used when the Arm does not expose them.
RX60_SPEED_LIMITS = np.deg2rad([287.0, 287.0, 319.0])


# ----------------------------------------------------------------------------------------------
# The kernels of the other packages (imported above): plant_step and control_step, the very same
# functions the plain path, the engine and the ROS nodes call.


# ----------------------------------------------------------------------------------------------
# Episode specification and its arrays

@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode except the controller.

    trajectory: name for ``fo_robot_sim.trajectory.get_trajectory`` ('circle' is the tuning path,
    'figure_eight' the robustness path). duration: seconds (None: the trajectory's own length;
    shorter truncates). dq_limit_factor: divergence bound as a multiple of the joint speed limits.
    oustaloup_N, wb, wh: Oustaloup approximation of the fractional operators.
    """
    trajectory: str = "circle"
    friction: bool = False
    disturbance: bool = False
    dt: float = 1e-3
    substeps: int = 1
    duration: Optional[float] = None
    oustaloup_N: int = 5
    wb: float = 1e-2
    wh: float = 1e2
    dq_limit_factor: float = 10.0

    def replace(self, **kw) -> "EpisodeSpec":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class EpisodeData:
    """Arrays of an episode (shared by all lanes): t (N,), qref, dqref, dist (N, 3), P, limits."""
    spec: EpisodeSpec
    t: np.ndarray
    qref: np.ndarray
    dqref: np.ndarray
    dist: np.ndarray
    P: np.ndarray
    dq_limit: np.ndarray
    q0: np.ndarray = field(init=False)
    dq0: np.ndarray = field(init=False)

    def __post_init__(self):
        self.q0 = self.qref[0].copy()
        self.dq0 = self.dqref[0].copy()

    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])


def default_speed_limits(arm=None) -> np.ndarray:
    """Joint speed limits (rad/s) of ``arm`` if it exposes them, else the RX-60's nominal ones."""
    if arm is not None:
        for name in ("dq_max", "speed_limits", "velocity_limits", "dq_limit", "qd_max", "vmax",
                     "joint_speed_limits", "max_velocity"):
            v = getattr(arm, name, None)
            if v is not None and not callable(v):
                v = np.asarray(v, dtype=np.float64).reshape(-1)
                if v.size >= 3 and np.all(np.isfinite(v[:3])) and np.all(v[:3] > 0):
                    return v[:3].copy()
    return RX60_SPEED_LIMITS.copy()


def _call_flexible(fn, *args, **kw):
    """Call fn with only the keyword arguments its signature accepts."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return fn(*args, **kw)
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return fn(*args, **kw)
    return fn(*args, **{k: v for k, v in kw.items() if k in params})


def _disturbance_series(t):
    from fo_robot_sim.disturbance import disturbance_torque
    try:
        d = np.asarray(disturbance_torque(t), dtype=np.float64)
        if d.shape == (t.shape[0], 3):
            return d
        if d.shape == (3, t.shape[0]):
            return np.ascontiguousarray(d.T)
    except Exception:  # scalar-only implementation
        pass
    return np.array([np.asarray(disturbance_torque(float(tk)), dtype=np.float64).reshape(3)
                     for tk in t])


def _load_trajectory(name, dt, duration):
    from fo_robot_sim.trajectory import get_trajectory
    kw = {"dt": dt}
    if duration is not None:
        kw["duration"] = duration
    traj = _call_flexible(get_trajectory, name, **kw)
    return traj


@functools.lru_cache(maxsize=4)
def _plant(friction: bool):
    """(P, speed limits) of the RX-60 plant (the fit takes a while: once per process)."""
    from fo_robot_sim.model import Arm
    from fo_robot_sim.plant import plant_params
    arm = Arm.rx60()
    P = np.ascontiguousarray(np.asarray(_call_flexible(plant_params, arm, friction=bool(friction)),
                                        dtype=np.float64))
    return P, default_speed_limits(arm)


@functools.lru_cache(maxsize=8)
def _cached_trajectory(name, dt, duration):
    return _load_trajectory(name, dt, duration)


def _build_data(spec: EpisodeSpec, traj=None) -> EpisodeData:
    if traj is None:
        traj = _cached_trajectory(spec.trajectory, spec.dt, spec.duration)
    t = np.ascontiguousarray(np.asarray(traj.t, dtype=np.float64))
    qref = np.ascontiguousarray(np.asarray(traj.q, dtype=np.float64))
    dqref = np.ascontiguousarray(np.asarray(traj.dq, dtype=np.float64))
    if t.ndim != 1 or qref.shape != (t.shape[0], 3) or dqref.shape != qref.shape:
        raise ValueError("trajectory must give t (N,), q and dq (N, 3)")
    if t.shape[0] > 1:
        step = float(t[1] - t[0])
        if abs(step - spec.dt) > 1e-9 * max(1.0, spec.dt):
            raise ValueError(f"trajectory step {step} differs from the episode dt {spec.dt}")
    if spec.duration is not None:
        n = int(round(spec.duration / spec.dt))
        if n < 1:
            raise ValueError("duration must be at least one step")
        if n > t.shape[0]:
            raise ValueError(f"duration {spec.duration} s exceeds the trajectory "
                             f"({t.shape[0] * spec.dt:.3f} s)")
        t, qref, dqref = t[:n].copy(), qref[:n].copy(), dqref[:n].copy()
    if spec.disturbance:
        dist = np.ascontiguousarray(_disturbance_series(t))
    else:
        dist = np.zeros_like(qref)
    P, speed = _plant(bool(spec.friction))
    lim = speed * float(spec.dq_limit_factor)
    return EpisodeData(spec, t, qref, dqref, dist, P, np.ascontiguousarray(lim))


@functools.lru_cache(maxsize=16)
def _cached_data(spec: EpisodeSpec) -> EpisodeData:
    return _build_data(spec)


def episode_data(spec: EpisodeSpec | None = None, trajectory=None) -> EpisodeData:
    """The arrays of ``spec`` (cached per spec); ``trajectory`` (a Trajectory) overrides the name."""
    spec = spec or EpisodeSpec()
    if trajectory is not None:
        return _build_data(spec, trajectory)
    return _cached_data(spec)


# ----------------------------------------------------------------------------------------------
# Controller arrays

def validate_params(ctype, params) -> np.ndarray:
    """Check a parameter batch and return it as float64 (B, 3*P).

    Raises ValueError (before anything runs) for an unknown type, a wrong shape, and any NaN,
    infinite or out-of-bounds value (``fo_controllers.laws.normalize_params`` names candidate,
    joint, parameter and range)."""
    from fo_controllers.laws import CONTROLLER_TYPES, normalize_params
    if ctype not in CONTROLLER_TYPES:
        raise ValueError(f"unknown controller type {ctype!r}; choose one of {CONTROLLER_TYPES}")
    p = normalize_params(ctype, params)
    return np.ascontiguousarray(p.reshape(p.shape[0], -1))


def controller_arrays(spec: EpisodeSpec, ctype, params):
    """(coef, state) of ``ControlLaw(ctype, params)`` as C-contiguous lanes-last float64."""
    from fo_controllers.laws import ControlLaw
    x = validate_params(ctype, params)
    law = _call_flexible(ControlLaw, ctype, x, dt=spec.dt, N=spec.oustaloup_N, wb=spec.wb, wh=spec.wh)
    coef = np.ascontiguousarray(np.asarray(law.coef, dtype=np.float64))
    state = np.ascontiguousarray(np.asarray(law.state, dtype=np.float64))
    if coef.ndim != 3 or state.ndim != 3 or coef.shape[2] != x.shape[0] or state.shape[2] != x.shape[0]:
        raise RuntimeError(f"ControlLaw gave coef {coef.shape}, state {state.shape} for B={x.shape[0]}")
    return coef, state


# ----------------------------------------------------------------------------------------------
# Results

@dataclass
class EpisodeResult:
    """Metrics of B candidates (batch-leading). Time series only when recorded: (B, N, 3)."""
    itae: np.ndarray
    iae: np.ndarray
    ise: np.ndarray
    itse: np.ndarray
    itae_joint: np.ndarray
    iae_joint: np.ndarray
    ise_joint: np.ndarray
    itse_joint: np.ndarray
    mae: np.ndarray
    rms_torque: np.ndarray
    diverged: np.ndarray
    steps_completed: np.ndarray
    penalty: np.ndarray
    n_steps: int
    t: Optional[np.ndarray] = None
    q: Optional[np.ndarray] = None
    dq: Optional[np.ndarray] = None
    e: Optional[np.ndarray] = None
    de: Optional[np.ndarray] = None
    u: Optional[np.ndarray] = None
    tau: Optional[np.ndarray] = None

    def cost(self, objective="itae") -> np.ndarray:
        """Objective per candidate; diverged candidates cost the penalty (finite, never NaN)."""
        return _m.cost_from_sums(self.__dict__, objective)

    def __len__(self):
        return int(self.itae.shape[0])

    def summary(self, i=0) -> dict:
        """Plain-Python metrics of candidate i."""
        return {
            "itae": float(self.itae[i]), "iae": float(self.iae[i]), "ise": float(self.ise[i]),
            "itse": float(self.itse[i]),
            "itae_joint": self.itae_joint[i].tolist(),
            "mae": self.mae[i].tolist(), "rms_torque": self.rms_torque[i].tolist(),
            "diverged": bool(self.diverged[i]), "steps_completed": int(self.steps_completed[i]),
            "n_steps": int(self.n_steps), "cost_itae": float(self.cost("itae")[i]),
        }


def result_from_sums(data, sums, nd, alive, rec=None) -> "EpisodeResult":
    """EpisodeResult from the engine's outputs (:func:`evaluate_arrays`)."""
    d = _m.finalize(sums, nd, alive == 0.0, data.n_steps, data.spec.dt)
    res = EpisodeResult(n_steps=data.n_steps, **d)
    if rec is not None:
        q, dq, u = (np.ascontiguousarray(np.transpose(a, (2, 0, 1))) for a in rec)  # (B, N, 3)
        res.t = data.t.copy()
        res.q, res.dq, res.u = q, dq, u
        res.e = data.qref[None] - q
        res.de = data.dqref[None] - dq
        res.tau = u + data.dist[None]
    return res


# ----------------------------------------------------------------------------------------------
# Plain path

def run_episode(spec: EpisodeSpec | None, ctype, params, record=False, data: EpisodeData | None = None):
    """Plain path: Python loop over time, one ``control_step`` + ``plant_step`` call per step for
    the whole batch. params: (3*P,), (3, P), (B, 3*P) or (B, 3, P). Returns :class:`EpisodeResult`
    (time series (B, N, 3) when ``record``)."""
    spec = spec or EpisodeSpec()
    data = data or episode_data(spec)
    coef, state = controller_arrays(spec, ctype, params)
    state = state.copy()
    B = coef.shape[2]
    N = data.n_steps
    dt, sub = float(spec.dt), int(spec.substeps)
    q = np.ascontiguousarray(np.repeat(data.q0[:, None], B, axis=1))
    dq = np.ascontiguousarray(np.repeat(data.dq0[:, None], B, axis=1))
    u = np.zeros((3, B))
    tau = np.zeros((3, B))
    e = np.zeros((3, B))
    de = np.zeros((3, B))
    sums = np.zeros((_m.NSUMS, 3, B))
    nd = np.zeros(B)
    alive = np.where(np.isfinite(coef).all(axis=(0, 1)) & np.isfinite(state).all(axis=(0, 1)), 1.0, 0.0)
    lim = data.dq_limit[:, None]
    rec = None
    if record:
        rec = (np.zeros((N, 3, B)), np.zeros((N, 3, B)), np.zeros((N, 3, B)))
    with np.errstate(all="ignore"):
        _plain_loop(data, coef, state, q, dq, u, tau, e, de, sums, nd, alive, lim, rec, dt, sub)
    return result_from_sums(data, sums, nd, alive, rec)


def _plain_loop(data, coef, state, q, dq, u, tau, e, de, sums, nd, alive, lim, rec, dt, sub):
    for k in range(data.n_steps):
        tk = data.t[k]
        np.subtract(data.qref[k][:, None], q, out=e)
        np.subtract(data.dqref[k][:, None], dq, out=de)
        control_step(e, de, coef, state, u)
        ok = (alive > 0.0) & (np.abs(u) < np.inf).all(axis=0)
        alive[...] = np.where(ok, alive, 0.0)
        np.add(u, data.dist[k][:, None], out=tau)
        ae = np.abs(e)
        e2 = e * e
        sums[_m.S_ITAE] += np.where(ok, tk * ae, 0.0)
        sums[_m.S_IAE] += np.where(ok, ae, 0.0)
        sums[_m.S_ISE] += np.where(ok, e2, 0.0)
        sums[_m.S_ITSE] += np.where(ok, tk * e2, 0.0)
        sums[_m.S_U2] += np.where(ok, u * u, 0.0)
        nd += alive
        if rec is not None:
            rec[0][k] = q
            rec[1][k] = dq
            rec[2][k] = u
        plant_step(q, dq, tau, data.P, dt, sub)
        st = ((np.abs(q) < np.inf) & (np.abs(dq) <= lim)).all(axis=0)
        alive[...] = np.where(st, alive, 0.0)


# ----------------------------------------------------------------------------------------------
# Compiled engine

_L = LANES
_NSUMS = _m.NSUMS
_INF = np.inf


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _engine(coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
            sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record, lanes):
    """Swarm engine. coef (3, NC, B), state0 (3, NS, B) lanes-last; q0, dq0 (3,); qref, dqref,
    dist (N, 3); tgrid (N,); P plant parameters; dqlim (3,). Outputs: sums_out (NSUMS, 3, B),
    nd_out (B,) samples accumulated, alive_out (B,) 1.0 if the lane completed without diverging;
    rec_* (N, 3, B) time series when ``record`` (else dummies). ``lanes``: chunk width W.

    ``prange`` over chunks of W lanes, each run by :func:`_run_chunk` (a plain njit function: a
    parfor body holding the inlined kernels took ~15x longer to compile)."""
    B = coef.shape[2]
    nchunk = (B + lanes - 1) // lanes
    for c in numba.prange(nchunk):
        if lanes == _L:
            _run_chunk8(c * lanes, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt,
                        substeps, dqlim, sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record)
        else:
            _run_chunk(c * lanes, lanes, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt,
                       substeps, dqlim, sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record)


@numba.njit(cache=True, error_model="numpy")
def _run_chunk(b0, lanes, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
               sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record):
    """A chunk of any width ``lanes`` (see :func:`_chunk_body`)."""
    _chunk_body(b0, lanes, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
                sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record)


@numba.njit(cache=True, error_model="numpy")
def _run_chunk8(b0, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
                sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record):
    """A chunk of exactly LANES = 8 lanes: the width is a literal, so every lane loop is one
    512-bit vector and ``control_step`` takes its unrolled fast path."""
    _chunk_body(b0, _L, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
                sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record)


# Groups of a chunk's work buffer wk (NG, 3, W): positions, velocities, errors, torques,
# the metric sums (G_S0 .. G_S0 + NSUMS - 1) and one group of per-lane rows (alive, samples).
G_Q, G_DQ, G_E, G_DE, G_U, G_TAU, G_S0 = 0, 1, 2, 3, 4, 5, 6
G_LANE = G_S0 + _NSUMS
NG = G_LANE + 1


@numba.njit(inline="always")
def _chunk_body(b0, lanes, coef, state0, q0, dq0, qref, dqref, dist, tgrid, P, dt, substeps, dqlim,
                sums_out, nd_out, alive_out, rec_q, rec_dq, rec_u, record):
    """Lanes b0 .. b0+W-1 of the swarm over the whole episode (see :func:`_engine`).

    The chunk copies its lanes into contiguous buffers (lanes past B are padded with copies of
    lane B-1) and runs the whole time loop on them. All per-lane vectors of the chunk live in one
    work buffer ``wk`` (NG, 3, W) (groups ``G_*``) and the kernels get (3, W) views of it: one
    base pointer with constant row distances, so LLVM proves the lane loops free of overlaps
    (separate allocations would need run-time checks, too many to vectorise)."""
    B = coef.shape[2]
    NC = coef.shape[1]
    NSt = state0.shape[1]
    N = qref.shape[0]
    L = lanes
    cf = np.empty((3, NC, L))
    st = np.empty((3, NSt, L))
    wk = np.zeros((NG, 3, L))
    for l in range(L):
        wk[G_LANE, 0, l] = 1.0
    for l in range(L):
        src = min(b0 + l, B - 1)          # pad the last chunk with copies of lane B-1
        fin = True
        for j in range(3):
            for m in range(NC):
                v = coef[j, m, src]
                cf[j, m, l] = v
                fin = fin and abs(v) < _INF
            for m in range(NSt):
                v = state0[j, m, src]
                st[j, m, l] = v
                fin = fin and abs(v) < _INF
            wk[G_Q, j, l] = q0[j]
            wk[G_DQ, j, l] = dq0[j]
        if not fin:
            wk[G_LANE, 0, l] = 0.0
    q = wk[G_Q]
    dq = wk[G_DQ]
    e = wk[G_E]
    de = wk[G_DE]
    u = wk[G_U]
    pq, pdq, ptau, pP = data_ptr(q), data_ptr(dq), data_ptr(wk[G_TAU]), data_ptr(P)
    l0, l1, l2 = dqlim[0], dqlim[1], dqlim[2]
    for k in range(N):
        tk = tgrid[k]
        for j in range(3):
            qr = qref[k, j]
            dqr = dqref[k, j]
            for l in range(L):
                wk[G_E, j, l] = qr - wk[G_Q, j, l]
                wk[G_DE, j, l] = dqr - wk[G_DQ, j, l]
        control_step(e, de, cf, st, u)
        d0, d1, d2 = dist[k, 0], dist[k, 1], dist[k, 2]
        for l in range(L):
            u0 = wk[G_U, 0, l]
            u1 = wk[G_U, 1, l]
            u2 = wk[G_U, 2, l]
            okl = (abs(u0) < _INF) & (abs(u1) < _INF) & (abs(u2) < _INF)
            a = wk[G_LANE, 0, l] if okl else 0.0
            wk[G_LANE, 0, l] = a
            wk[G_LANE, 1, l] += a
            ok = a > 0.0
            for j in range(3):
                ev = wk[G_E, j, l]
                ae = abs(ev)
                e2 = ev * ev
                uu = wk[G_U, j, l]
                wk[G_S0, j, l] += (tk * ae) if ok else 0.0
                wk[G_S0 + 1, j, l] += ae if ok else 0.0
                wk[G_S0 + 2, j, l] += e2 if ok else 0.0
                wk[G_S0 + 3, j, l] += (tk * e2) if ok else 0.0
                wk[G_S0 + 4, j, l] += (uu * uu) if ok else 0.0
            wk[G_TAU, 0, l] = u0 + d0
            wk[G_TAU, 1, l] = u1 + d1
            wk[G_TAU, 2, l] = u2 + d2
        if record:
            for j in range(3):
                for l in range(L):
                    b = b0 + l
                    if b < B:
                        rec_q[k, j, b] = wk[G_Q, j, l]
                        rec_dq[k, j, b] = wk[G_DQ, j, l]
                        rec_u[k, j, b] = wk[G_U, j, l]
        plant_step_ptr(pq, pdq, ptau, pP, L, dt, substeps)   # plant_step, checked once
        nalive = 0
        for l in range(L):
            okl = ((abs(wk[G_Q, 0, l]) < _INF) & (abs(wk[G_Q, 1, l]) < _INF)
                   & (abs(wk[G_Q, 2, l]) < _INF)
                   & (abs(wk[G_DQ, 0, l]) <= l0) & (abs(wk[G_DQ, 1, l]) <= l1)
                   & (abs(wk[G_DQ, 2, l]) <= l2))
            a = wk[G_LANE, 0, l] if okl else 0.0
            wk[G_LANE, 0, l] = a
            nalive += 1 if a > 0.0 else 0
        if nalive == 0:
            break
    for l in range(L):
        b = b0 + l
        if b < B:
            for j in range(3):
                for s in range(_NSUMS):
                    sums_out[s, j, b] = wk[G_S0 + s, j, l]
            nd_out[b] = wk[G_LANE, 1, l]
            alive_out[b] = wk[G_LANE, 0, l]



_ENGINE = None


def _deps_stamp():
    """Hash of the sources the engine inlines (numba's cache only checks this file's stamp)."""
    import fo_controllers.laws as laws
    import fo_robot_sim.plant as plant
    h = hashlib.sha256()
    mods = [laws, plant]
    for extra in ("fo_robot_sim.fastmath",):
        try:
            mods.append(__import__(extra, fromlist=["x"]))
        except Exception:
            pass
    for mod in mods:
        try:
            with open(mod.__file__, "rb") as f:
                h.update(f.read())
        except OSError:
            h.update(repr(mod).encode())
    h.update(numba.__version__.encode())
    return h.hexdigest()


def _engine_fn():
    """The compiled engine; its on-disk cache is dropped when a kernel it inlines has changed."""
    global _ENGINE
    if _ENGINE is None:
        eng = _engine
        try:
            cache = eng._cache
            stamp_file = os.path.join(cache._cache_path, "episode_engine.deps")
            caches = (cache, _run_chunk._cache, _run_chunk8._cache)
            stamp = _deps_stamp()
            old = None
            if os.path.exists(stamp_file):
                with open(stamp_file) as f:
                    old = f.read().strip()
            if old != stamp:
                for c in caches:
                    c.flush()
                tmp = stamp_file + f".{os.getpid()}.tmp"
                with open(tmp, "w") as f:
                    f.write(stamp)
                os.replace(tmp, stamp_file)
        except Exception:  # cache not writable or numba internals changed: compile as usual
            pass
        _ENGINE = eng
    return _ENGINE


def chunk_lanes(B, threads=None) -> int:
    """Default chunk width: LANES = 8 for any batch. An 8-lane chunk is one 512-bit vector per
    lane loop, its whole state (FOPTID: ~24 KB) stays in L1, and it is the width of the
    control kernel's unrolled fast path; the threads take chunks one at a time. (Measured,
    ``benchmarks/bench_engine.py --lanes 8,16,32``: FOPTID 2,400 / 850 / 990 episodes/s.)
    Results do not depend on it."""
    return LANES


def evaluate_arrays(data: EpisodeData, coef, state, record=False, lanes=None):
    """Run the engine on lanes-last controller arrays; returns (sums, nd, alive, rec).

    lanes: candidates per chunk (default :func:`chunk_lanes`); any value >= 1 gives the same
    results, it only changes speed."""
    eng = _engine_fn()
    lanes = chunk_lanes(coef.shape[2]) if lanes is None else int(lanes)
    if lanes < 1:
        raise ValueError("lanes must be >= 1")
    coef = np.ascontiguousarray(coef, dtype=np.float64)
    state = np.ascontiguousarray(state, dtype=np.float64)
    check_params(data.P)      # the engine calls the plant's unchecked worker
    if int(data.spec.substeps) < 1:
        raise ValueError("substeps must be >= 1")
    B = coef.shape[2]
    N = data.n_steps
    sums = np.zeros((_m.NSUMS, 3, B))
    nd = np.zeros(B)
    alive = np.zeros(B)
    shape = (N, 3, B) if record else (1, 1, 1)
    rq, rdq, ru = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    if B > 0:
        # dynamic scheduling, one chunk at a time: chunks whose lanes all diverge end early
        with numba.parallel_chunksize(1):
            eng(coef, state, data.q0, data.dq0, data.qref, data.dqref, data.dist, data.t, data.P,
                float(data.spec.dt), int(data.spec.substeps), data.dq_limit,
                sums, nd, alive, rq, rdq, ru, bool(record), int(lanes))
    return sums, nd, alive, ((rq, rdq, ru) if record else None)


def evaluate(spec: EpisodeSpec | None, ctype, params, record=False, data: EpisodeData | None = None):
    """Compiled engine: the whole batch ``params`` (B, 3*P) in one parallel njit call.
    Same semantics and bits as :func:`run_episode`."""
    spec = spec or EpisodeSpec()
    data = data or episode_data(spec)
    coef, state = controller_arrays(spec, ctype, params)
    sums, nd, alive, rec = evaluate_arrays(data, coef, state, record)
    return result_from_sums(data, sums, nd, alive, rec)


def engine_cached() -> bool:
    """True when numba's on-disk cache holds a current compilation of the engine."""
    try:
        return len(_engine_fn()._cache._cache_file._load_index()) > 0
    except Exception:
        return False


def warmup():
    """Compile the engine, or load it from numba's on-disk cache (a 2-step episode)."""
    spec = EpisodeSpec(duration=0.002)
    x = np.zeros((1, 9))
    x[0, 0::3] = 1.0
    evaluate(spec, "PID", x)


def make_objective(spec: EpisodeSpec | None, ctype, objective="itae"):
    """Cost function for a tuner: X (B, 3*P) -> (B,) float64, penalty for diverged candidates."""
    if objective not in _m.OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {_m.OBJECTIVES}")
    spec = spec or EpisodeSpec()
    data = episode_data(spec)

    def f(X):
        return evaluate(spec, ctype, X, data=data).cost(objective)

    f.spec, f.ctype, f.objective = spec, ctype, objective
    return f
