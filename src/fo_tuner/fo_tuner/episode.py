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
* :func:`evaluate`: one njit call (``parallel=True``) for a whole swarm. The candidates are
  copied into contiguous ``(..., W)`` chunk buffers (W = ``LANES = 8`` from :func:`chunk_lanes`,
  one 512-bit vector; any W >= 1 as a run-time argument) that run the time loop. W = 8 runs
  ``prange`` over *groups* of chunks (each on one thread, about two per thread: ``_groups``),
  each group segment by segment (``PRUNE_EVERY * COMPACT_EVERY`` steps) with lane
  compaction: after each segment the lanes that diverged or were pruned are written out and
  the live ones packed into as few chunks as they fill, so no chunk keeps stepping lanes whose
  result is settled. That chunk loop is specialised to the literal width 8 (each lane loop one
  512-bit vector, ``control_step`` on its unrolled fast path); other widths run one chunk per
  task, without compaction. One compiled signature serves every controller type and width
  (the arrays differ only in size), ``cache=True``. Tasks (groups, or chunks) are scheduled
  dynamically: ``prange`` runs one worker per thread, and each worker takes the next task from
  a shared atomic counter (``fastmath.fetch_add``) when it is free, the larger groups first.
  (numba's own schedule hands each thread one contiguous block of the iterations, with every
  threading layer and also under ``numba.parallel_chunksize(1)``: measured, see the README.)
  Lanes are independent: a candidate's bits depend neither on B, W, the grouping, the
  schedule, its slot nor its batch-mates.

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
from pathlib import Path
from typing import Optional

import numba
import numpy as np
from fo_controllers.laws import control_step
from fo_robot_sim.fastmath import (VLANES, data_ptr, fetch_add, m8_and, m8_count, v8_abs,
                                   v8_add, v8_gt, v8_le, v8_load, v8_lt, v8_mul, v8_splat,
                                   v8_store, v8_sub, v8_where, zeros_aligned)
from fo_robot_sim.plant import check_params, plant_step, plant_step8, plant_step_ptr

from . import metrics as _m

__all__ = [
    "LANES", "EpisodeSpec", "EpisodeData", "EpisodeResult", "episode_data",
    "validate_params", "controller_arrays", "run_episode", "evaluate", "evaluate_arrays",
    "make_objective", "default_speed_limits", "warmup", "engine_cached", "chunk_lanes",
    "result_from_sums", "applied_torque", "evaluate_scenarios", "ScenarioResult",
    "robust_reduce", "scenario_thresholds", "ROBUST_STATS", "SCENARIO_FIELDS", "PRUNE_EVERY",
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

def _triple(x, name):
    try:
        a = np.broadcast_to(np.asarray(x, dtype=np.float64), (3,))
    except (TypeError, ValueError):
        raise ValueError(f"EpisodeSpec.{name}: expected a number or 3 numbers, got {x!r}") from None
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"EpisodeSpec.{name}: expected finite values >= 0, got {x!r}")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode except the controller.

    trajectory: name for ``fo_robot_sim.trajectory.get_trajectory`` ('circle' is the tuning path,
    'figure_eight' the robustness path). duration: seconds (None: the trajectory's own length;
    shorter truncates). dq_limit_factor: divergence bound as a multiple of the joint speed limits.
    oustaloup_N, wb, wh: Oustaloup approximation of the fractional operators.

    Robustness scenario (defaults = the paper's protocol, every default keeps the nominal bits):

    * ``delay`` (int samples >= 0): actuation delay; the command u_k computed at step k is applied
      from step k + delay: ``tau[k] = u[k - delay] + dist[k]``, u = 0 before the first command
      arrives (the delay line starts at zeros). Metrics stay on e_k and on u_k as computed.
    * ``mass_scale``, ``inertia_scale`` (per link, or one number), ``payload`` (kg, point mass at
      the wrist centre), ``friction_scale`` (multiplies Table 2's Fc and Fv when ``friction``),
      ``armature`` (per joint kg m^2; None = the arm YAML's): the plant is
      ``plant_params(Arm.rx60().perturbed(...), friction=friction)``.
    * ``disturbance_scale``: None = Eq. 31 as printed (peaks 500 / 700 / 900 N m); a float f =
      Eq. 31's shape with its peak at f x each joint's rated torque (``Arm.rated_torque``).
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
    delay: int = 0
    mass_scale: tuple = (1.0, 1.0, 1.0)
    inertia_scale: tuple = (1.0, 1.0, 1.0)
    payload: float = 0.0
    friction_scale: float = 1.0
    armature: Optional[tuple] = None
    disturbance_scale: Optional[float] = None

    def __post_init__(self):
        d = self.delay
        if isinstance(d, bool) or int(d) != d or int(d) < 0:
            raise ValueError(f"EpisodeSpec.delay: expected an int >= 0 (samples), got {d!r}")
        object.__setattr__(self, "delay", int(d))
        object.__setattr__(self, "mass_scale", _triple(self.mass_scale, "mass_scale"))
        object.__setattr__(self, "inertia_scale", _triple(self.inertia_scale, "inertia_scale"))
        if self.armature is not None:
            object.__setattr__(self, "armature", _triple(self.armature, "armature"))
        for name in ("payload", "friction_scale"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"EpisodeSpec.{name}: expected a finite value >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        if self.disturbance_scale is not None:
            v = float(self.disturbance_scale)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"EpisodeSpec.disturbance_scale: expected a finite value >= 0 "
                                 f"or None, got {v!r}")
            object.__setattr__(self, "disturbance_scale", v)

    def replace(self, **kw) -> "EpisodeSpec":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("mass_scale", "inertia_scale", "armature"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d

    def plant_key(self) -> tuple:
        """What selects the plant P (cached per distinct key)."""
        return (bool(self.friction), self.mass_scale, self.inertia_scale, self.payload,
                self.friction_scale if self.friction else 1.0, self.armature)

    @property
    def nominal_plant(self) -> bool:
        return self.plant_key()[1:] == ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0), 0.0, 1.0, None)


#: fields of EpisodeSpec that only describe a robustness scenario (not the reference / controller)
SCENARIO_FIELDS = ("friction", "disturbance", "dq_limit_factor", "delay", "mass_scale",
                   "inertia_scale", "payload", "friction_scale", "armature", "disturbance_scale")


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
    delay: int = 0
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


@functools.lru_cache(maxsize=64)
def _accepted(fn):
    """Keyword names fn accepts (None: any); inspect.signature costs ~0.7 ms a call."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return None
    return frozenset(params)


def _call_flexible(fn, *args, **kw):
    """Call fn with only the keyword arguments its signature accepts."""
    try:
        names = _accepted(fn)
    except TypeError:                 # unhashable callable
        names = None
    if names is None:
        return fn(*args, **kw)
    return fn(*args, **{k: v for k, v in kw.items() if k in names})


def _disturbance_series(t, scale=None):
    """Eq. 31 on the grid t -> (N, 3); ``scale`` f: its shape with the peak at f x rated torque."""
    from fo_robot_sim import disturbance as _dm
    if scale is not None:
        eq31 = getattr(_dm, "eq31", None)
        peak = float(scale) * np.asarray(_rated_torque(), dtype=np.float64)
        if eq31 is not None:
            d = np.asarray(_call_flexible(eq31, t, peak=peak), dtype=np.float64)
            if d.shape == (t.shape[0], 3):
                return np.ascontiguousarray(d)
        # fallback: the printed series scaled per joint (printed peak = amplitude + offset)
        printed_peak = np.asarray(_dm.EQ31_AMPLITUDE, float) + np.asarray(_dm.EQ31_OFFSET, float)
        return np.ascontiguousarray(_disturbance_series(t) * (peak / printed_peak))
    disturbance_torque = _dm.disturbance_torque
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


@functools.lru_cache(maxsize=1)
def _rated_torque():
    from fo_robot_sim.model import Arm
    arm = Arm.rx60()
    r = getattr(arm, "rated_torque", None)
    if r is None:
        r = getattr(arm, "tau_max")
    return tuple(float(v) for v in np.asarray(r, dtype=np.float64).reshape(3))


def _load_trajectory(name, dt, duration):
    from fo_robot_sim.trajectory import get_trajectory
    kw = {"dt": dt}
    if duration is not None:
        kw["duration"] = duration
    traj = _call_flexible(get_trajectory, name, **kw)
    return traj


@functools.lru_cache(maxsize=64)
def _plant(key):
    """(P, speed limits) of the RX-60 plant of ``EpisodeSpec.plant_key()``: the closed-form
    fit (~0.25 s) once per machine and source version, kept on disk (:func:`_plant_file`),
    then once per process from there."""
    if isinstance(key, (bool, np.bool_)):           # old call form _plant(friction)
        key = (bool(key), (1.0,) * 3, (1.0,) * 3, 0.0, 1.0, None)
    f = _plant_file(key)
    if f is not None:
        try:
            with np.load(f) as z:
                P, speed = z["P"].copy(), z["speed"].copy()
            check_params(P)
            return P, speed
        except Exception:                           # absent, partial or foreign: fit again
            pass
    P, speed = _fit_plant(key)
    if f is not None:
        try:
            f.parent.mkdir(parents=True, exist_ok=True)
            tmp = f.with_name(f"{f.stem}.{os.getpid()}.tmp.npz")
            np.savez(tmp, P=P, speed=speed)
            os.replace(tmp, f)
        except OSError:
            pass
    return P, speed


def _plant_file(key):
    """Where the fit of plant ``key`` is kept: ``<fo-ros cache>/plant/<hash>.npz``, the hash over
    the key, numpy's version and every source and data file of ``fo_robot_sim`` (the model,
    the fit, the arm YAMLs), so that any change of those fits again. None when
    ``FO_PLANT_CACHE=0``. The fit is seeded, so a kept P is the bits a fresh fit gives."""
    if os.environ.get("FO_PLANT_CACHE", "1").strip() == "0":
        return None
    try:
        import platform
        import fo_robot_sim
        from fo_robot_sim.numba_cache import cache_root
        h = hashlib.sha256(repr(key).encode())
        h.update(f"{np.__version__} {platform.machine()}".encode())
        pkg = Path(fo_robot_sim.__file__).resolve().parent
        for src in sorted(pkg.glob("*.py")) + sorted((pkg / "data").glob("*.yaml")):
            h.update(src.name.encode())
            h.update(src.read_bytes())
        return cache_root().parent / "plant" / f"{h.hexdigest()[:32]}.npz"
    except Exception:
        return None


def _fit_plant(key):
    from fo_robot_sim.model import Arm
    from fo_robot_sim.plant import plant_params
    friction, ms, js, payload, fs, arma = key
    arm = Arm.rx60()
    if key[1:] != ((1.0,) * 3, (1.0,) * 3, 0.0, 1.0, None):
        if not hasattr(arm, "perturbed"):
            raise ValueError("plant variants need fo_robot_sim.model.Arm.perturbed")
        arm = arm.perturbed(mass_scale=ms, inertia_scale=js, payload=payload, friction_scale=fs,
                            armature=None if arma is None else np.asarray(arma))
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
        dist = np.ascontiguousarray(_disturbance_series(t, spec.disturbance_scale))
    else:
        dist = np.zeros_like(qref)
    P, speed = _plant(spec.plant_key())
    lim = speed * float(spec.dq_limit_factor)
    return EpisodeData(spec, t, qref, dqref, dist, P, np.ascontiguousarray(lim), int(spec.delay))


@functools.lru_cache(maxsize=64)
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
    #: (B,) bool: the lane was stopped early by exact pruning (:func:`evaluate_arrays`
    #: ``thresholds``); its metrics cover the completed part and its cost is a lower bound of
    #: the full episode's, at least its threshold. None when no pruning was asked for.
    pruned: Optional[np.ndarray] = None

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


def applied_torque(u, dist, delay):
    """tau[k] = u[k - delay] + dist[k] (u = 0 before step ``delay``); u (..., N, 3), dist (N, 3)."""
    u = np.asarray(u, dtype=np.float64)
    d = int(delay)
    if d == 0:
        return u + dist
    us = np.zeros_like(u)
    if d < u.shape[-2]:
        us[..., d:, :] = u[..., :u.shape[-2] - d, :]
    return us + dist


def result_from_sums(data, sums, nd, alive, rec=None, pruned=None) -> "EpisodeResult":
    """EpisodeResult from the engine's outputs (:func:`evaluate_arrays`)."""
    d = _m.finalize(sums, nd, alive == 0.0, data.n_steps, data.spec.dt)
    res = EpisodeResult(n_steps=data.n_steps, **d)
    if pruned is not None:
        res.pruned = np.asarray(pruned) > 0.0
    if rec is not None:
        q, dq, u = (np.ascontiguousarray(np.transpose(a, (2, 0, 1))) for a in rec)  # (B, N, 3)
        res.t = data.t.copy()
        res.q, res.dq, res.u = q, dq, u
        res.e = data.qref[None] - q
        res.de = data.dqref[None] - dq
        res.tau = applied_torque(u, data.dist[None], data.delay)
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
    ring = np.zeros((int(data.delay), 3, B))      # delay line: u of the last `delay` steps
    with np.errstate(all="ignore"):
        _plain_loop(data, coef, state, q, dq, u, tau, e, de, sums, nd, alive, lim, rec, dt, sub,
                    ring)
    return result_from_sums(data, sums, nd, alive, rec)


def _plain_loop(data, coef, state, q, dq, u, tau, e, de, sums, nd, alive, lim, rec, dt, sub,
                ring):
    D = ring.shape[0]
    for k in range(data.n_steps):
        tk = data.t[k]
        np.subtract(data.qref[k][:, None], q, out=e)
        np.subtract(data.dqref[k][:, None], dq, out=de)
        control_step(e, de, coef, state, u)
        ok = (alive > 0.0) & (np.abs(u) < np.inf).all(axis=0)
        alive[...] = np.where(ok, alive, 0.0)
        if D == 0:
            np.add(u, data.dist[k][:, None], out=tau)
        else:                                    # tau_k = u_{k-D} + d_k, then store u_k
            slot = k % D
            np.add(ring[slot], data.dist[k][:, None], out=tau)
            ring[slot] = u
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
def _engine(coef, state0, q0, dq0, qref, dqref, dists, tgrid, Ps, dt, substeps, dqlims, delays,
            thr, prune_row, prune_every, sums_out, nd_out, alive_out, pruned_out,
            rec_q, rec_dq, rec_u, record, lanes, groups, workers):
    """Swarm engine over S scenarios. coef (3, NC, B), state0 (3, NS, B) lanes-last (the B
    candidates, shared by every scenario); q0, dq0 (3,); qref, dqref (N, 3); tgrid (N,);
    per scenario s: dists[s] (N, 3) disturbance, Ps[s] plant parameters, dqlims[s] (3,) speed
    bound, delays[s] actuation delay (samples). Output lane o = s * B + b (scenario-major):
    sums_out (NSUMS, 3, S*B), nd_out (S*B,) samples accumulated, alive_out (S*B,) 1.0 if the
    lane completed without diverging, pruned_out (S*B,) 1.0 if pruned; rec_* (N, 3, S*B) time
    series when ``record`` (else dummies). ``lanes``: chunk width W. thr (S*B,): pruning
    thresholds (inf: never), checked every ``prune_every`` steps on the ``prune_row`` sums.

    W = 8: S x ``groups`` groups of chunks (a group is one scenario's share of the chunks, the
    larger groups first), each run by :func:`_run_group8` with lane compaction; other W: the
    S x ceil(B / W) chunks, each run by :func:`_run_chunk`. ``prange`` runs ``workers`` workers
    (the thread count), each taking the next group or chunk from a shared counter when it is
    free. (Both runners are plain njit functions: a parfor body holding the inlined kernels
    took ~15x longer to compile.)"""
    B = coef.shape[2]
    S = Ps.shape[0]
    ncs = (B + lanes - 1) // lanes
    G = min(max(groups, 1), ncs)
    per_s = G if lanes == _L else ncs     # tasks a scenario: groups (W = 8) or chunks
    n = S * per_s
    nxt = np.zeros(8, np.int64)           # the next task to take (padded to 64 bytes)
    for _t in numba.prange(max(1, min(workers, n))):
        t = fetch_add(nxt, 0, 1)
        while t < n:
            s = t // per_s
            i = t - s * per_s
            if lanes == _L:               # groups of 8-lane chunks with lane compaction
                b_lo, b_hi = _group_span(i, ncs, G, B)
                if b_hi > b_lo:
                    _run_group8(s, b_lo, b_hi, coef, state0, q0, dq0, qref, dqref, dists,
                                tgrid, Ps, dt, substeps, dqlims, delays, thr, prune_row,
                                prune_every, sums_out, nd_out, alive_out, pruned_out, rec_q,
                                rec_dq, rec_u, record)
            else:
                _run_chunk(s, i * lanes, lanes, coef, state0, q0, dq0, qref, dqref, dists,
                           tgrid, Ps, dt, substeps, dqlims, delays, thr, prune_row,
                           prune_every, sums_out, nd_out, alive_out, pruned_out, rec_q, rec_dq,
                           rec_u, record)
            t = fetch_add(nxt, 0, 1)


@numba.njit(inline="always")
def _group_span(i, ncs, G, B):
    """Lanes [b_lo, b_hi) of group i of G over a scenario's ncs 8-lane chunks (B lanes): the
    first ncs mod G groups one chunk larger (the larger first, for the dynamic schedule)."""
    q = ncs // G
    r = ncs - q * G
    return min(B, (i * q + min(i, r)) * _L), min(B, ((i + 1) * q + min(i + 1, r)) * _L)


@numba.njit(cache=True, error_model="numpy")
def _run_chunk(s, b0, lanes, coef, state0, q0, dq0, qref, dqref, dists, tgrid, Ps, dt, substeps,
               dqlims, delays, thr, prune_row, prune_every, sums_out, nd_out, alive_out,
               pruned_out, rec_q, rec_dq, rec_u, record):
    """One chunk of any width ``lanes``: candidates b0 .. b0 + lanes - 1 of scenario s, the
    whole episode without compaction (see :func:`_group_body`)."""
    _group_body(s, b0, min(coef.shape[2], b0 + lanes), lanes, False, coef, state0, q0, dq0,
                qref, dqref, dists, tgrid, Ps, dt, substeps, dqlims, delays, thr, prune_row,
                prune_every, sums_out, nd_out, alive_out, pruned_out, rec_q, rec_dq, rec_u,
                record)


@numba.njit(cache=True, error_model="numpy")
def _run_group8(s, b_lo, b_hi, coef, state0, q0, dq0, qref, dqref, dists, tgrid, Ps, dt,
                substeps, dqlims, delays, thr, prune_row, prune_every, sums_out, nd_out,
                alive_out, pruned_out, rec_q, rec_dq, rec_u, record):
    """Candidates b_lo .. b_hi - 1 of scenario s in chunks of exactly LANES = 8 lanes, with lane
    compaction (see :func:`_group_body`): the width is a literal, so every lane loop is one
    512-bit vector and ``control_step`` takes its unrolled fast path."""
    _group_body(s, b_lo, b_hi, _L, True, coef, state0, q0, dq0, qref, dqref, dists, tgrid, Ps,
                dt, substeps, dqlims, delays, thr, prune_row, prune_every, sums_out, nd_out,
                alive_out, pruned_out, rec_q, rec_dq, rec_u, record)


# Groups of a chunk's work buffer wk (NG + D, 3, W): positions, velocities, errors, torques,
# the metric sums (G_S0 .. G_S0 + NSUMS - 1), one group of per-lane rows (alive, samples,
# pruned) and, from NG on, the delay line (D groups: u of the last D steps, slot k % D).
G_Q, G_DQ, G_E, G_DE, G_U, G_TAU, G_S0 = 0, 1, 2, 3, 4, 5, 6
G_LANE = G_S0 + _NSUMS
NG = G_LANE + 1


@numba.njit(inline="always")
def _errors8(w, k, qref, dqref):
    """The error loop of :func:`_segment` for 8 lanes, as vectors: e = q_ref - q, de = dq_ref - dq
    (``w`` the chunk's work buffer, row (g, j) at (3 g + j) 8)."""
    for j in range(3):
        v8_store(w, 8 * (3 * G_E + j), v8_sub(v8_splat(qref[k, j]), v8_load(w, 8 * (3 * G_Q + j))))
        v8_store(w, 8 * (3 * G_DE + j),
                 v8_sub(v8_splat(dqref[k, j]), v8_load(w, 8 * (3 * G_DQ + j))))


@numba.njit(inline="always")
def _sums8(w, tk, d0, d1, d2):
    """The metric-sum and torque loop of :func:`_segment` for 8 lanes, as vectors (the same
    operations lane by lane)."""
    zero = v8_splat(0.0)
    inf = v8_splat(_INF)
    oU = 8 * 3 * G_U
    oA = 8 * 3 * G_LANE
    u0 = v8_load(w, oU)
    u1 = v8_load(w, oU + 8)
    u2 = v8_load(w, oU + 16)
    okl = m8_and(m8_and(v8_lt(v8_abs(u0), inf), v8_lt(v8_abs(u1), inf)), v8_lt(v8_abs(u2), inf))
    a = v8_where(okl, v8_load(w, oA), zero)
    v8_store(w, oA, a)
    v8_store(w, oA + 8, v8_add(v8_load(w, oA + 8), a))
    ok = v8_gt(a, zero)
    t = v8_splat(tk)
    for j in range(3):
        ev = v8_load(w, 8 * (3 * G_E + j))
        ae = v8_abs(ev)
        e2 = v8_mul(ev, ev)
        uu = v8_load(w, 8 * (3 * G_U + j))
        o = 8 * (3 * G_S0 + j)
        v8_store(w, o, v8_add(v8_load(w, o), v8_where(ok, v8_mul(t, ae), zero)))
        v8_store(w, o + 24, v8_add(v8_load(w, o + 24), v8_where(ok, ae, zero)))
        v8_store(w, o + 48, v8_add(v8_load(w, o + 48), v8_where(ok, e2, zero)))
        v8_store(w, o + 72, v8_add(v8_load(w, o + 72), v8_where(ok, v8_mul(t, e2), zero)))
        v8_store(w, o + 96, v8_add(v8_load(w, o + 96), v8_where(ok, v8_mul(uu, uu), zero)))
    oT = 8 * 3 * G_TAU
    v8_store(w, oT, v8_add(u0, v8_splat(d0)))
    v8_store(w, oT + 8, v8_add(u1, v8_splat(d1)))
    v8_store(w, oT + 16, v8_add(u2, v8_splat(d2)))


@numba.njit(inline="always")
def _alive8(w, l0, l1, l2):
    """The divergence check of :func:`_segment` for 8 lanes, as vectors; returns the live count."""
    inf = v8_splat(_INF)
    oQ = 8 * 3 * G_Q
    oDQ = 8 * 3 * G_DQ
    oA = 8 * 3 * G_LANE
    okl = m8_and(m8_and(m8_and(m8_and(m8_and(
        v8_lt(v8_abs(v8_load(w, oQ)), inf), v8_lt(v8_abs(v8_load(w, oQ + 8)), inf)),
        v8_lt(v8_abs(v8_load(w, oQ + 16)), inf)),
        v8_le(v8_abs(v8_load(w, oDQ)), v8_splat(l0))),
        v8_le(v8_abs(v8_load(w, oDQ + 8)), v8_splat(l1))),
        v8_le(v8_abs(v8_load(w, oDQ + 16)), v8_splat(l2)))
    zero = v8_splat(0.0)
    a = v8_where(okl, v8_load(w, oA), zero)
    v8_store(w, oA, a)
    return m8_count(v8_gt(a, zero))


@numba.njit(inline="always")
def _segment(lanes, k0, k1, cf, st, wk, th, ids, qref, dqref, dist, tgrid, P, dt, substeps,
             lim, D, pr, prune_every, record, rec_q, rec_dq, rec_u):
    """Steps k0 .. k1-1 of one chunk of W = ``lanes`` lanes: coefficients cf (3, NC, W),
    controller state st (3, NS, W), work buffer wk (NG + D, 3, W) (groups ``G_*``), pruning
    thresholds th (W,), ids (W,) the output lane of each slot (-1: padding, not recorded).
    The chunk stops early once every lane diverged or was pruned.

    All per-lane vectors live in ``wk`` and the kernels get (3, W) views of it: one base pointer
    with constant row distances, so LLVM proves the lane loops free of overlaps (separate
    allocations would need run-time checks, too many to vectorise). With W = 8 the error, sum
    and divergence loops are written as 512-bit vector operations instead (:func:`_errors8`,
    :func:`_sums8`, :func:`_alive8` on ``fastmath.f64x8``; numba left them scalar and
    branchy): the same operations lane by lane, so the same bits.

    Delay D > 0: after the lane loop has formed tau = u_k + d_k, one more loop swaps in the
    delay line: tau = u_{k-D} + d_k, u_k stored (D = 0 skips it: the nominal path is unchanged).
    Pruning: at every step k = m * prune_every - 1 a live lane whose partial objective (the
    same sums and operations as :func:`fo_tuner.metrics.finalize`) is >= its threshold is
    marked pruned and stops there (its sums and samples freeze, as a diverged lane's do; it is
    reported alive, its cost being the lower bound reached)."""
    L = lanes
    q = wk[G_Q]
    dq = wk[G_DQ]
    e = wk[G_E]
    de = wk[G_DE]
    u = wk[G_U]
    pq, pdq, ptau, pP = data_ptr(q), data_ptr(dq), data_ptr(wk[G_TAU]), data_ptr(P)
    l0, l1, l2 = lim[0], lim[1], lim[2]
    nextcheck = (k0 // prune_every + 1) * prune_every - 1
    vec = L == VLANES                     # 8 lanes: the lane loops as 512-bit vectors
    w = data_ptr(wk)
    for k in range(k0, k1):
        tk = tgrid[k]
        if vec:
            _errors8(w, k, qref, dqref)
        else:
            for j in range(3):
                qr = qref[k, j]
                dqr = dqref[k, j]
                for l in range(L):
                    wk[G_E, j, l] = qr - wk[G_Q, j, l]
                    wk[G_DE, j, l] = dqr - wk[G_DQ, j, l]
        control_step(e, de, cf, st, u)
        d0, d1, d2 = dist[k, 0], dist[k, 1], dist[k, 2]
        if vec:
            _sums8(w, tk, d0, d1, d2)
        else:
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
        if D > 0:                         # tau_k = u_{k-D} + d_k; the line keeps u_k
            slot = NG + k % D
            for j in range(3):
                dj = dist[k, j]
                for l in range(L):
                    uo = wk[slot, j, l]
                    wk[slot, j, l] = wk[G_U, j, l]
                    wk[G_TAU, j, l] = uo + dj
        if record:
            for j in range(3):
                for l in range(L):
                    o = ids[l]
                    if o >= 0:
                        rec_q[k, j, o] = wk[G_Q, j, l]
                        rec_dq[k, j, o] = wk[G_DQ, j, l]
                        rec_u[k, j, o] = wk[G_U, j, l]
        if vec and substeps == 1:
            plant_step8(pq, pdq, ptau, pP, dt)                   # the same for 8 lanes
        else:
            plant_step_ptr(pq, pdq, ptau, pP, L, dt, substeps)   # plant_step, checked once
        if k == nextcheck:                # exact pruning: partial cost, as metrics.finalize
            nextcheck += prune_every
            for l in range(L):
                pc = (wk[pr, 0, l] * dt + wk[pr, 1, l] * dt) + wk[pr, 2, l] * dt
                if (pc >= th[l]) & (wk[G_LANE, 0, l] > 0.0):
                    wk[G_LANE, 2, l] = 1.0
                    wk[G_LANE, 0, l] = 0.0    # frozen from here on
        if vec:
            nalive = _alive8(w, l0, l1, l2)
        else:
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


@numba.njit(inline="always")
def _copy_lane(cf, st, wk, th, ids, ca, la, cb, lb, NG_D):
    """Slot (cb, lb) of a group's buffers := slot (ca, la): every row (coefficients, controller
    state, work groups with the delay line), threshold and output lane."""
    NC = cf.shape[1]
    NSt = st.shape[1]
    for j in range(3):
        for m in range(NC):
            cf[3 * cb + j, m, lb] = cf[3 * ca + j, m, la]
        for m in range(NSt):
            st[3 * cb + j, m, lb] = st[3 * ca + j, m, la]
    for g in range(NG_D):
        for j in range(3):
            wk[NG_D * cb + g, j, lb] = wk[NG_D * ca + g, j, la]
    th[cb, lb] = th[ca, la]
    ids[cb, lb] = ids[ca, la]


@numba.njit(inline="always")
def _store_lane(wk, c, l, o, NG_D, sums_out, nd_out, alive_out, pruned_out):
    """Output lane o := slot (c, l); a pruned lane is reported alive (it did not diverge)."""
    r = NG_D * c
    for j in range(3):
        for m in range(_NSUMS):
            sums_out[m, j, o] = wk[r + G_S0 + m, j, l]
    nd_out[o] = wk[r + G_LANE, 1, l]
    p = wk[r + G_LANE, 2, l]
    pruned_out[o] = p
    alive_out[o] = 1.0 if p != 0.0 else wk[r + G_LANE, 0, l]


@numba.njit(inline="always")
def _compact(lanes, nact, cf, st, wk, th, ids, NG_D, final, sums_out, nd_out, alive_out,
             pruned_out):
    """After a segment: write out the lanes that are done (diverged or pruned, or all when
    ``final``), move the live ones into the first ceil(live / W) chunks and fill those chunks'
    free slots with copies of a live lane of the same chunk (padding, ids -1). Returns the
    number of chunks still to run."""
    L = lanes
    nlive = 0
    for c in range(nact):
        r = NG_D * c
        for l in range(L):
            o = ids[c, l]
            if o < 0:
                continue
            if final or wk[r + G_LANE, 0, l] == 0.0:
                _store_lane(wk, c, l, o, NG_D, sums_out, nd_out, alive_out, pruned_out)
                ids[c, l] = -1
            else:
                nlive += 1
    if final or nlive == 0:
        return 0
    cn = (nlive + L - 1) // L
    fc = 0                                # next free slot (fc, fl) in chunks < cn
    fl = 0
    for c in range(cn, nact):
        for l in range(L):
            if ids[c, l] < 0:
                continue
            while ids[fc, fl] >= 0:
                fl += 1
                if fl == L:
                    fl = 0
                    fc += 1
            _copy_lane(cf, st, wk, th, ids, c, l, fc, fl, NG_D)
            ids[c, l] = -1
    for c in range(cn):                   # < W free slots in all: each chunk has a live lane
        src = 0
        while ids[c, src] < 0:
            src += 1
        for l in range(L):
            if ids[c, l] < 0:
                _copy_lane(cf, st, wk, th, ids, c, src, c, l, NG_D)
                ids[c, l] = -1
    return cn


@numba.njit(inline="always")
def _group_body(s, b_lo, b_hi, lanes, compact, coef, state0, q0, dq0, qref, dqref, dists, tgrid,
                Ps, dt, substeps, dqlims, delays, thr, prune_row, prune_every, sums_out, nd_out,
                alive_out, pruned_out, rec_q, rec_dq, rec_u, record):
    """Candidates b_lo .. b_hi-1 of the swarm in scenario s over the whole episode, as chunks of
    W = ``lanes`` lanes on one thread (see :func:`_engine`).

    The group copies its candidates into contiguous chunk buffers (the last chunk padded with
    copies of lane b_hi - 1) and runs the time loop on them (:func:`_segment`). With
    ``compact`` (and not ``record``), it runs segment by segment, ``prune_every *
    COMPACT_EVERY`` steps, chunk after chunk; after each segment the lanes that diverged or were
    pruned are written out and the live ones packed into as few chunks as they fill
    (:func:`_compact`), so no chunk keeps computing lanes whose result is settled. A lane's
    operations do not depend on its slot or its chunk-mates (every slot runs the same
    instructions and a stopped lane is frozen), so its bits are the same in any grouping,
    width and batch."""
    B = coef.shape[2]
    NC = coef.shape[1]
    NSt = state0.shape[1]
    N = qref.shape[0]
    L = lanes
    D = delays[s]
    NG_D = NG + D
    o0 = s * B
    n = b_hi - b_lo
    C = (n + L - 1) // L
    cf = zeros_aligned(3 * C, NC, L)      # chunk c: rows 3c .. 3c+2 (cache-line aligned:
    st = zeros_aligned(3 * C, NSt, L)     # no split 512-bit accesses)
    wk = zeros_aligned(NG_D * C, 3, L)    # chunk c: groups NG_D c .. NG_D (c + 1) - 1
    th = np.empty((C, L))
    ids = np.empty((C, L), np.int64)
    for i in range(C * L):
        c = i // L
        l = i - c * L
        src = b_lo + min(i, n - 1)        # pad the last chunk with copies of lane b_hi - 1
        ids[c, l] = o0 + b_lo + i if i < n else -1
        th[c, l] = thr[o0 + src]
        fin = True
        for j in range(3):
            for m in range(NC):
                v = coef[j, m, src]
                cf[3 * c + j, m, l] = v
                fin = fin and abs(v) < _INF
            for m in range(NSt):
                v = state0[j, m, src]
                st[3 * c + j, m, l] = v
                fin = fin and abs(v) < _INF
            wk[NG_D * c + G_Q, j, l] = q0[j]
            wk[NG_D * c + G_DQ, j, l] = dq0[j]
        wk[NG_D * c + G_LANE, 0, l] = 1.0 if fin else 0.0
    dist = dists[s]
    P = Ps[s]
    lim = dqlims[s]
    pr = G_S0 + prune_row
    # recording: one segment, so that each lane's series runs on to the step its chunk stops at
    seg = prune_every * COMPACT_EVERY if compact and not record else N
    nact = C
    k = 0
    while nact > 0:
        k1 = min(N, (k // seg + 1) * seg)     # through the next compaction step
        for c in range(nact):
            _segment(L, k, k1, cf[3 * c:3 * c + 3], st[3 * c:3 * c + 3],
                     wk[NG_D * c:NG_D * (c + 1)], th[c], ids[c], qref, dqref, dist, tgrid, P,
                     dt, substeps, lim, D, pr, prune_every, record, rec_q, rec_dq, rec_u)
        k = k1
        nact = _compact(L, nact, cf, st, wk, th, ids, NG_D, k >= N, sums_out, nd_out,
                        alive_out, pruned_out)


_ENGINE = None


def _engine_fn():
    """The compiled engine; its on-disk cache is dropped when a kernel it inlines has changed."""
    global _ENGINE
    if _ENGINE is None:
        eng = _engine
        import fo_controllers.laws as laws
        import fo_robot_sim.fastmath as fastmath
        import fo_robot_sim.plant as plant
        from fo_robot_sim.numba_cache import flush_if_inlined_changed
        flush_if_inlined_changed((_engine, _run_chunk, _run_group8), (laws, plant, fastmath),
                                 "episode_engine")
        _ENGINE = eng
    return _ENGINE


def chunk_lanes(B, threads=None) -> int:
    """Default chunk width: LANES = 8 for any batch. An 8-lane chunk is one 512-bit vector per
    lane loop, its whole state (FOPTID: ~24 KB) stays in L1, and it is the width of the
    control kernel's unrolled fast path; the threads take chunks one at a time. (Measured,
    ``benchmarks/bench_engine.py --lanes 8,16,32``: FOPTID 2,400 / 850 / 990 episodes/s.)
    Results do not depend on it."""
    return LANES


#: pruning check cadence (steps): a lane's partial cost is compared with its threshold every
#: PRUNE_EVERY steps (50 ms of episode): often enough to stop early, too rare to cost time.
PRUNE_EVERY = 50
#: lane compaction cadence (pruning checks): the 8-lane engine packs its live lanes every
#: COMPACT_EVERY * PRUNE_EVERY steps (200 ms). 1, 4 and 10 gave the protocol's engine time per
#: type within noise of each other (one process, 10 runs a type); results do not depend on it.
COMPACT_EVERY = 4


def _stack_scenarios(datas):
    """Engine arrays of several EpisodeData sharing the reference: Ps, dists, dqlims, delays."""
    d0 = datas[0]
    for d in datas[1:]:
        if (d.n_steps != d0.n_steps or d.spec.dt != d0.spec.dt
                or d.spec.substeps != d0.spec.substeps
                or not np.array_equal(d.qref, d0.qref) or not np.array_equal(d.dqref, d0.dqref)
                or not np.array_equal(d.t, d0.t)):
            raise ValueError("scenarios must share the trajectory, dt, duration and substeps "
                             "(they differ only in plant, friction, delay and disturbance)")
    for d in datas:
        check_params(d.P)     # the engine calls the plant's unchecked worker
    Ps = np.ascontiguousarray(np.stack([d.P for d in datas]))
    dists = np.ascontiguousarray(np.stack([d.dist for d in datas]))
    dqlims = np.ascontiguousarray(np.stack([d.dq_limit for d in datas]))
    delays = np.array([int(d.delay) for d in datas], dtype=np.int64)
    if np.any(delays < 0):
        raise ValueError("delay must be >= 0")
    return Ps, dists, dqlims, delays


def _prune_thresholds(thresholds, n, objective):
    """Validated per-lane thresholds (n,) float64: inf where pruning is not exact (a threshold
    above PENALTY_BASE could be undercut by a divergence penalty)."""
    if thresholds is None:
        return np.full(n, np.inf), 0
    if objective not in _m.OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {_m.OBJECTIVES}")
    thr = np.array(thresholds, dtype=np.float64).reshape(-1)
    if thr.shape[0] != n:
        raise ValueError(f"thresholds: expected {n} values, got {thr.shape[0]}")
    thr[~(thr <= _m.PENALTY_BASE)] = np.inf          # NaN, inf, > PENALTY_BASE: never prune
    row = {"itae": _m.S_ITAE, "iae": _m.S_IAE, "ise": _m.S_ISE, "itse": _m.S_ITSE}[objective]
    return thr, row


def _groups(S):
    """Chunk groups per scenario (each runs on one thread, compacting its lanes): one when
    numba runs one thread (the tuner's processes), else about two per thread, for the dynamic
    schedule to balance the threads (3, 4 and 6 a thread made a 2-thread tuning slower: fewer
    lanes to compact together; README). Results do not depend on it."""
    T = numba.get_num_threads()
    if T <= 1:
        return 1
    return max(1, -(-2 * T // S))


def _engine_args(datas, coef, state, record=False, lanes=None, thresholds=None,
                 objective="itae", prune_every=None):
    """The argument tuple of one :func:`_engine` call (its outputs, zeroed, among them)."""
    lanes = chunk_lanes(coef.shape[2]) if lanes is None else int(lanes)
    if lanes < 1:
        raise ValueError("lanes must be >= 1")
    coef = np.ascontiguousarray(coef, dtype=np.float64)
    state = np.ascontiguousarray(state, dtype=np.float64)
    Ps, dists, dqlims, delays = _stack_scenarios(datas)
    d0 = datas[0]
    if int(d0.spec.substeps) < 1:
        raise ValueError("substeps must be >= 1")
    S = len(datas)
    B = coef.shape[2]
    N = d0.n_steps
    thr, row = _prune_thresholds(thresholds, S * B, objective)
    pe = PRUNE_EVERY if prune_every is None else int(prune_every)
    if pe < 1:
        raise ValueError("prune_every must be >= 1")
    sums = np.zeros((_m.NSUMS, 3, S * B))
    nd = np.zeros(S * B)
    alive = np.zeros(S * B)
    pruned = np.zeros(S * B)
    shape = (N, 3, S * B) if record else (1, 1, 1)
    rq, rdq, ru = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    # one worker per thread, each taking the next task when free (see _engine)
    return (coef, state, d0.q0, d0.dq0, d0.qref, d0.dqref, dists, d0.t, Ps,
            float(d0.spec.dt), int(d0.spec.substeps), dqlims, delays, thr, int(row), pe,
            sums, nd, alive, pruned, rq, rdq, ru, bool(record), int(lanes),
            _groups(S), numba.get_num_threads())


#: :func:`_engine`'s parameter names, in order: where its outputs sit in the argument tuple of
#: :func:`_engine_args`, and how many of its arguments (all up to ``record``) it passes on to a
#: runner after the runner's three indices
_ENGINE_PARAMS = tuple(inspect.signature(_engine.py_func).parameters)
_OUTPUTS = slice(_ENGINE_PARAMS.index("sums_out"), _ENGINE_PARAMS.index("rec_u") + 1)
_RUNNER_ARGS = _ENGINE_PARAMS.index("record") + 1


def _run_engine(datas, coef, state, record=False, lanes=None, thresholds=None,
                objective="itae", prune_every=None):
    eng = _engine_fn()
    args = _engine_args(datas, coef, state, record, lanes, thresholds, objective, prune_every)
    sums, nd, alive, pruned, rq, rdq, ru = args[_OUTPUTS]
    if args[0].shape[2] > 0:
        eng(*args)
    return sums, nd, alive, pruned, ((rq, rdq, ru) if record else None)


def evaluate_arrays(data: EpisodeData, coef, state, record=False, lanes=None, thresholds=None,
                    objective="itae"):
    """Run the engine on lanes-last controller arrays; returns (sums, nd, alive, rec).

    lanes: candidates per chunk (default :func:`chunk_lanes`); any value >= 1 gives the same
    results, it only changes speed. thresholds (B,) (optional): exact pruning, see
    :func:`evaluate` (the pruned flags are then :func:`last_pruned`'s)."""
    sums, nd, alive, pruned, rec = _run_engine([data], coef, state, record, lanes, thresholds,
                                               objective)
    _LAST_PRUNED[0] = pruned
    return sums, nd, alive, rec


_LAST_PRUNED = [None]


def last_pruned():
    """(B,) float64 pruned flags of the last :func:`evaluate_arrays` call of this thread."""
    return _LAST_PRUNED[0]


def evaluate(spec: EpisodeSpec | None, ctype, params, record=False, data: EpisodeData | None = None,
             thresholds=None, objective="itae"):
    """Compiled engine: the whole batch ``params`` (B, 3*P) in one parallel njit call.
    Same semantics and bits as :func:`run_episode`.

    ``thresholds`` (B,) (optional): exact early pruning for a tuner. A lane whose partial
    ``objective`` (ITAE etc. only grow along an episode) reaches its threshold stops early
    (checked every ``PRUNE_EVERY`` steps) and is flagged in ``result.pruned``; its cost is then
    a lower bound of the full episode's cost, and is >= its threshold. The other lanes' bits are
    unchanged. Thresholds above PENALTY_BASE (or inf / NaN) never prune."""
    spec = spec or EpisodeSpec()
    data = data or episode_data(spec)
    coef, state = controller_arrays(spec, ctype, params)
    sums, nd, alive, pruned, rec = _run_engine([data], coef, state, record,
                                               thresholds=thresholds, objective=objective)
    return result_from_sums(data, sums, nd, alive, rec,
                            None if thresholds is None else pruned)


# ----------------------------------------------------------------------------------------------
# Scenarios: one engine call, S scenarios x B candidates

ROBUST_STATS = ("mean", "worst")


def _check_scenario_specs(specs):
    specs = [s or EpisodeSpec() for s in specs]
    if not specs:
        raise ValueError("at least one scenario is needed")
    ref = specs[0]
    for sp in specs[1:]:
        for f in ("trajectory", "dt", "substeps", "duration", "oustaloup_N", "wb", "wh"):
            if getattr(sp, f) != getattr(ref, f):
                raise ValueError(f"scenarios must share {f!r} ({getattr(ref, f)!r} vs "
                                 f"{getattr(sp, f)!r}); they differ in "
                                 f"{', '.join(SCENARIO_FIELDS)}")
    return specs


@dataclass
class ScenarioResult:
    """Metrics of B candidates under S scenarios: ``results[s]`` is scenario s's
    :class:`EpisodeResult` (batch-leading, (B,) ...), bit for bit what ``evaluate(specs[s], ...)``
    gives (except for pruned lanes when thresholds were given)."""
    specs: list
    results: list

    def cost(self, objective="itae") -> np.ndarray:
        """(S, B) costs (penalty for diverged lanes)."""
        return np.stack([r.cost(objective) for r in self.results])

    def robust_cost(self, objective="itae", stat="mean") -> np.ndarray:
        """(B,) robust cost: mean (sum in scenario order / S) or worst (max) over scenarios."""
        return robust_reduce(self.cost(objective), stat)

    @property
    def pruned(self):
        if self.results[0].pruned is None:
            return None
        return np.stack([r.pruned for r in self.results])

    @property
    def diverged(self) -> np.ndarray:
        return np.stack([r.diverged for r in self.results])

    def __len__(self):
        return len(self.results[0])


def robust_reduce(costs, stat="mean") -> np.ndarray:
    """(S, B) -> (B,): 'mean' = (c_0 + c_1 + ... ) / S in scenario order, 'worst' = max."""
    c = np.asarray(costs, dtype=np.float64)
    if stat not in ROBUST_STATS:
        raise ValueError(f"unknown robust statistic {stat!r}; choose one of {ROBUST_STATS}")
    if stat == "worst":
        return c.max(axis=0)
    acc = c[0].copy()
    for s in range(1, c.shape[0]):
        acc = acc + c[s]
    return acc / float(c.shape[0])


def scenario_thresholds(thresholds, S, stat="mean"):
    """Per-scenario engine thresholds (S, B) from robust-cost thresholds (B,), exact: a lane
    of scenario s whose cost reaches T[s, b] proves robust_cost[b] >= thresholds[b] (costs are
    >= 0; mean: T = thr * S rounded up, worst: T = thr)."""
    thr = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if stat == "worst" or S == 1:
        T = thr.copy()
    else:
        T = np.nextafter(thr * float(S), np.inf)
    T[~(T <= _m.PENALTY_BASE)] = np.inf
    return np.ascontiguousarray(np.broadcast_to(T, (S, thr.shape[0])))


def evaluate_scenarios(specs, ctype, params, record=False, thresholds=None, objective="itae",
                       stat="mean", datas=None) -> ScenarioResult:
    """One engine call: the candidates ``params`` (B, 3*P) under each of the scenarios ``specs``
    (EpisodeSpecs sharing trajectory, dt, duration, substeps and Oustaloup settings). Lanes are
    S x B; each 8-lane chunk runs one scenario (its own plant P, delay, disturbance, speed
    bound). ``thresholds`` (B,): exact pruning against the robust cost ``stat`` of ``objective``
    (see :func:`scenario_thresholds`). Returns :class:`ScenarioResult`; ``.cost()`` (S, B),
    ``.robust_cost(objective, stat)`` (B,)."""
    specs = _check_scenario_specs(list(specs))
    datas = datas or [episode_data(sp) for sp in specs]
    coef, state = controller_arrays(specs[0], ctype, params)
    S, B = len(specs), coef.shape[2]
    thr = None
    if thresholds is not None:
        thr = scenario_thresholds(thresholds, S, stat).reshape(-1)
    sums, nd, alive, pruned, rec = _run_engine(datas, coef, state, record, thresholds=thr,
                                               objective=objective)
    results = []
    for s, d in enumerate(datas):
        sl = slice(s * B, (s + 1) * B)
        r = None if rec is None else tuple(np.ascontiguousarray(a[:, :, sl]) for a in rec)
        results.append(result_from_sums(d, sums[:, :, sl], nd[sl], alive[sl], r,
                                        None if thresholds is None else pruned[sl]))
    return ScenarioResult(specs, results)


def engine_cached() -> bool:
    """True when numba's on-disk cache holds a current compilation of the engine."""
    try:
        return len(_engine_fn()._cache._cache_file._load_index()) > 0
    except Exception:
        return False


def _warmup_case():
    spec = EpisodeSpec(duration=0.002)
    x = np.zeros((1, 9))
    x[0, 0::3] = 1.0
    return spec, x


def warmup():
    """Compile the engine, or load it from numba's on-disk cache (a 2-step episode)."""
    spec, x = _warmup_case()
    evaluate(spec, "PID", x)


#: the engine's two runners, each a separate compilation (see :func:`compile_runner`)
RUNNERS = ("_run_group8", "_run_chunk")


def compile_runner(name):
    """Compile one of the engine's runners (:data:`RUNNERS`) into the on-disk cache, for the
    argument types every engine call passes (those of :func:`warmup`'s call). They are most of
    the engine's compile and independent of each other, so ``fo-precompile`` compiles them in
    two processes side by side; compiling :func:`_engine` then loads them."""
    if name not in RUNNERS:
        raise ValueError(f"no engine runner {name!r}; one of {RUNNERS}")
    _engine_fn()                       # the cache's stamp of the inlined sources, checked first
    spec, x = _warmup_case()
    coef, state = controller_arrays(spec, "PID", x)
    args = _engine_args([episode_data(spec)], coef, state)
    i64 = numba.types.int64
    # called from _engine as (s, b_lo, b_hi, ...) and (s, b0, lanes, ...): three int64 first
    sig = (i64, i64, i64) + tuple(numba.typeof(a) for a in args[:_RUNNER_ARGS])
    globals()[name].compile(sig)


#: relative safety margin of the staged robust thresholds (float sums of <= a few dozen
#: non-negative terms are exact to ~1e-15 relative; 1e-9 covers any rounding with room to spare)
_STAGE_MARGIN = 1e-9


def robust_stages(first, S):
    """The engine calls of a staged robust evaluation (:func:`_staged_robust_costs`): one
    scenario each, the scenarios ``first`` (the largest delay) first, then the others in
    order. Each call's lanes are pruned against what the calls before left of the robust
    threshold, so the later scenarios get the tighter budgets; ``benchmarks/bench_engine.py
    --robust-stages`` compares this with the two calls used before ([first, rest])."""
    return [[i] for i in first] + [[i] for i in range(S) if i not in first]


def _staged_robust_costs(specs, datas, first, ctype, X, thresholds, objective, stat,
                         stages=None):
    """(S, B) costs for a pruning tuner, in engine calls stage by stage (``stages``: lists of
    scenario indices, default :func:`robust_stages`, one scenario each): first the scenarios
    ``first`` (those with the largest delay: where candidates diverge, early), then the others
    for the candidates still able to beat their threshold, with thresholds lowered by what the
    stages before already know. A candidate whose known costs already prove robust_cost >=
    threshold (e.g. one that diverged under delay: a penalty >= PENALTY_BASE) skips the other
    scenarios (their costs stay 0, a lower bound). Exact for the optimiser (see
    ``Optimizer.prune_thresholds``): every returned robust cost of a skipped or pruned
    candidate is >= its threshold, every other one is bit for bit the full evaluation's.
    Returns (costs (S, B), lanes pruned or skipped)."""
    S = len(specs)
    stages = robust_stages(first, S) if stages is None else stages
    thr = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    coef, state = controller_arrays(specs[0], ctype, X)
    B = coef.shape[2]
    C = np.zeros((S, B))
    thr_ok = thr <= _m.PENALTY_BASE                         # else never prune (NaN, inf too)
    todo = np.arange(B)
    n_pruned = 0
    for j, stage in enumerate(stages):
        if j == 0:
            # the per-scenario lane threshold of a robust threshold (scenario_thresholds)
            T = scenario_thresholds(np.where(thr_ok, thr, np.inf), S, stat)[0].copy()
            sub = coef, state
        else:
            # what the known costs prove: mean >= fl(seq sum with the unknown ones 0) / S,
            # worst >= max
            known = robust_reduce(C, stat) if stat == "mean" else C.max(axis=0)
            skip = thr_ok[todo] & (known[todo] >= thr[todo])
            n_pruned += int(skip.sum()) * sum(len(st) for st in stages[j:])
            todo = todo[~skip]
            if not todo.size:
                break
            if stat == "mean":
                # lane threshold T: cost_s >= T proves sum >= S thr (1 + margin) - ... >= S thr
                K = np.zeros(B)
                for s_ in range(S):
                    K = K + C[s_]
                T = ((thr[todo] * float(S)) * (1.0 + _STAGE_MARGIN)
                     - K[todo] * (1.0 - _STAGE_MARGIN))
                T = np.maximum(T, 0.0)
            else:
                T = thr[todo].copy()
            T[~(thr_ok[todo] & (T <= _m.PENALTY_BASE))] = np.inf
            sub = np.ascontiguousarray(coef[:, :, todo]), np.ascontiguousarray(state[:, :, todo])
        T2 = np.ascontiguousarray(np.broadcast_to(T, (len(stage), todo.size))).reshape(-1)
        sums, nd, alive, pruned, _ = _run_engine([datas[i] for i in stage], *sub, thresholds=T2,
                                                 objective=objective)
        n_pruned += int((pruned > 0).sum())
        nb = todo.size
        for g, i in enumerate(stage):
            sl = slice(g * nb, (g + 1) * nb)
            C[i, todo] = result_from_sums(datas[i], sums[:, :, sl], nd[sl],
                                          alive[sl]).cost(objective)
    return C, n_pruned


def make_objective(spec, ctype, objective="itae", stat="mean"):
    """Cost function for a tuner: ``f(X, thresholds=None)``, X (B, 3*P) -> (B,) float64,
    penalty for diverged candidates. ``spec``: one EpisodeSpec, or a list of them (a robust
    objective: ``stat`` 'mean' or 'worst' over the scenarios, one engine call; with
    ``thresholds``, one a scenario, the largest delay first: :func:`_staged_robust_costs`).
    ``thresholds`` (B,): exact pruning (``Optimizer.prune_thresholds()``); ``f.pruned`` counts
    the pruned (or skipped) episodes, ``f.episodes`` all."""
    if objective not in _m.OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {_m.OBJECTIVES}")
    if stat not in ROBUST_STATS:
        raise ValueError(f"unknown robust statistic {stat!r}; choose one of {ROBUST_STATS}")
    if isinstance(spec, (list, tuple)):
        specs = _check_scenario_specs(list(spec))
        datas = [episode_data(sp) for sp in specs]

        delays = [sp.delay for sp in specs]
        first = [i for i, d in enumerate(delays) if d == max(delays)]
        staged = len(specs) > 1

        def f(X, thresholds=None):
            if thresholds is not None and staged:
                c, n_pruned = _staged_robust_costs(specs, datas, first, ctype, X, thresholds,
                                                   objective, stat, stages=f.stages)
                f.episodes += c.size
                f.pruned += n_pruned
                f.last = None
                return robust_reduce(c, stat)
            r = evaluate_scenarios(specs, ctype, X, thresholds=thresholds, objective=objective,
                                   stat=stat, datas=datas)
            f.episodes += r.cost().size
            if thresholds is not None:
                f.pruned += int(r.pruned.sum())
            f.last = r
            return r.robust_cost(objective, stat)
        f.spec, f.specs = specs[0], specs
        #: the engine calls of a pruned evaluation (robust_stages; a benchmark may set others)
        f.stages = robust_stages(first, len(specs))
    else:
        spec = spec or EpisodeSpec()
        data = episode_data(spec)

        def f(X, thresholds=None):
            r = evaluate(spec, ctype, X, data=data, thresholds=thresholds, objective=objective)
            f.episodes += len(r)
            if thresholds is not None:
                f.pruned += int(r.pruned.sum())
            f.last = r
            return r.cost(objective)
        f.spec, f.specs = spec, None

    f.ctype, f.objective, f.stat = ctype, objective, stat
    f.episodes, f.pruned, f.last = 0, 0, None
    return f
