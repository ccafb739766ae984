"""Reference trajectories: two wrist-centre paths in the RX-60 workspace, mapped to joint space.

The paper (section 5) gives neither reference path; spec section 5 asks for two task-space paths
inside the workspace, mapped to the joints by closed-form inverse kinematics, >= 10 s long.  Ours:

``'circle'`` (the tuning trajectory)
    A circle of radius 0.15 m, centre (0.40, 0.05, 0.40) m (about 0.4 m in front of the base
    axis, 6 cm above the shoulder), in a plane tilted 30 deg back from the vertical y-z plane:
    in-plane axes e1 = (0, 1, 0), e2 = (-sin 30, 0, cos 30), so that all three joints move
    (ranges about 42 / 54 / 30 deg on q1 / q2 / q3).  Period 4 s (steady speed 0.236 m/s); it
    starts at c + r e1 (the point at y = 0.20 m) and heads towards +e2 (up and in).
    Peak joint speeds about 42 / 43 / 24 deg/s; q3 stays in 73..103 deg (elbow far from
    straight), the wrist centre >= 0.33 m from the base axis.

``'figure_eight'`` (the "different trajectory" robustness test)
    A lemniscate of Gerono, x = c + A sin(phi) e1 + (B/2) sin(2 phi) e2, lobes side by side along
    e1 = (0, 1, 0), e2 = (sin 45, 0, cos 45) (a plane tilted 45 deg *forward*), A = 0.20 m,
    B = 0.12 m (0.40 m x 0.12 m overall), centre (0.30, 0.05, 0.55) m, period 6 s, starting at
    the crossing point (the centre).  Peak joint speeds about 44 / 24 / 40 deg/s, ranges about
    70 / 24 / 40 deg, q3 in 77..117 deg, wrist centre >= 0.27 m from the base axis.  Different
    centre, shape, plane, speed profile and period from the circle.

Timing: the path parameter phi(t) starts at rest with a C^3 blend: phi' = w * s(t / T_ramp) with
the quintic smoothstep s(u) = 10u^3 - 15u^4 + 6u^5 (s' = s'' = 0 at both ends), T_ramp = 1 s,
then phi' = w = 2 pi / period.  So x, dx, ddx (and q, dq, ddq) are continuous, the arm starts at
rest on the path (dq(0) = ddq(0) = 0), and the jerk is continuous too.  The path keeps going at
steady speed until the end of the trajectory (default 12 s: the Eq. 31 disturbance starts at 2 s).

Joint space: q = IK(x) on the fixed branch ``'left_up'`` (forward reach, elbow up: the branch that
contains the upright q = 0), dq = J^{-1} dx, ddq = J^{-1} (ddx - dJ dq), with J and dJ/dt the
analytic wrist-centre Jacobian and its derivative (:mod:`fo_robot_sim.kinematics`).  These are
exact (to rounding) derivatives of one another, so finite differences of q match dq and of dq match
ddq up to the finite-difference truncation error: central differences at dt = 1 ms are off by at
most about 1.2e-6 rad/s (dq) and 7e-6 rad/s^2 (ddq); the tests allow 1e-5 and 1e-4.

Sampling: ``t_k = k dt``, ``k = 0 .. N-1``, ``N = round(duration / dt)``: the episode runs N plant
steps and ends exactly at ``duration``.

Both paths stay inside the joint limits (with >= 10 deg to spare), away from the singular sets
(elbow at least 60 deg from straight, wrist centre at least 0.26 m from the base axis, smallest
singular value of J above 0.1 m) and far below the nominal joint speeds (287/287/319 deg/s; peaks
under 45 deg/s); ``Trajectory.summary()`` gives the figures, and the tests check them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import kinematics as kin

__all__ = ['Trajectory', 'PathSpec', 'CIRCLE', 'FIGURE_EIGHT', 'circle', 'figure_eight',
           'from_path', 'get_trajectory', 'TRAJECTORIES', 'trajectory_names', 'ramp_phase',
           'DEFAULT_DT', 'DEFAULT_DURATION', 'DEFAULT_BRANCH']

DEFAULT_DT = 1e-3
DEFAULT_DURATION = 12.0
DEFAULT_BRANCH = 'left_up'
DEFAULT_RAMP = 1.0


@dataclass
class Trajectory:
    """A sampled joint reference and its task-space wrist-centre path.

    ``t`` (N,); ``q``, ``dq``, ``ddq`` (N, 3) rad, rad/s, rad/s^2; ``x``, ``dx`` (N, 3) m, m/s
    (wrist centre); ``ddx`` (N, 3) m/s^2 when known.
    """
    name: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    ddx: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else float('nan')

    @property
    def n(self) -> int:
        return int(len(self.t))

    def __len__(self):
        return self.n

    @property
    def duration(self) -> float:
        """Simulated horizon ``N * dt`` (the last sample is at ``duration - dt``)."""
        return self.n * self.dt

    def summary(self) -> dict:
        """Extremes of the reference: joint ranges and peak speeds/accelerations (deg units)."""
        d = math.degrees
        return {
            'name': self.name,
            'n': self.n,
            'dt': self.dt,
            'q_min_deg': [d(v) for v in self.q.min(axis=0)],
            'q_max_deg': [d(v) for v in self.q.max(axis=0)],
            'dq_max_deg_s': [d(v) for v in np.abs(self.dq).max(axis=0)],
            'ddq_max_deg_s2': [d(v) for v in np.abs(self.ddq).max(axis=0)],
            'speed_max_m_s': float(np.linalg.norm(self.dx, axis=-1).max()),
            **{k: v for k, v in self.meta.items() if k in ('min_elbow_deg', 'min_axis_dist_m')},
        }


@dataclass(frozen=True)
class PathSpec:
    """A planar closed path c + a(phi) e1 + b(phi) e2, one loop per 2 pi of phi."""
    kind: str                 # 'circle' or 'gerono'
    centre: tuple
    e1: tuple
    e2: tuple
    size: tuple               # circle: (r,); gerono: (A, B)
    period: float             # s per loop at steady speed


_S30, _C30 = math.sin(math.radians(30.0)), math.cos(math.radians(30.0))
_S45 = math.sqrt(0.5)

#: tuning path: circle r = 0.15 m, 4 s per loop
CIRCLE = PathSpec('circle', (0.40, 0.05, 0.40), (0.0, 1.0, 0.0), (-_S30, 0.0, _C30), (0.15,), 4.0)
#: robustness path: lemniscate of Gerono, 0.40 m x 0.12 m, 6 s per loop
FIGURE_EIGHT = PathSpec('gerono', (0.30, 0.05, 0.55), (0.0, 1.0, 0.0), (_S45, 0.0, _S45),
                        (0.20, 0.12), 6.0)


def _shape(spec: PathSpec, phi):
    """Planar coordinates (a, b) and their first and second derivatives w.r.t. phi."""
    s, c = np.sin(phi), np.cos(phi)
    if spec.kind == 'circle':
        r = spec.size[0]
        return (r * c, r * s), (-r * s, r * c), (-r * c, -r * s)
    if spec.kind == 'gerono':
        A, B = spec.size
        s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
        return (A * s, 0.5 * B * s2), (A * c, B * c2), (-A * s, -2.0 * B * s2)
    raise ValueError(f'unknown path kind {spec.kind!r}')


def ramp_phase(t, omega, t_ramp=DEFAULT_RAMP):
    """Path parameter phi(t) and its first two derivatives, starting from rest.

    phi' = omega * s(t / t_ramp), s(u) = 10u^3 - 15u^4 + 6u^5 for 0 <= u <= 1, then omega.
    """
    t = np.asarray(t, dtype=float)
    if t_ramp <= 0:
        return omega * t, np.full_like(t, omega), np.zeros_like(t)
    u = np.clip(t / t_ramp, 0.0, 1.0)
    s = u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u ** 2 * (1.0 - u) ** 2                      # ds/du
    S = u ** 4 * (2.5 + u * (-3.0 + u))                        # int_0^u s
    ramping = t < t_ramp
    phi = np.where(ramping, omega * t_ramp * S, omega * (0.5 * t_ramp + (t - t_ramp)))
    dphi = omega * s
    ddphi = np.where(ramping, omega * ds / t_ramp, 0.0)
    return phi, dphi, ddphi


def from_path(spec: PathSpec, name: str, dt=DEFAULT_DT, duration=DEFAULT_DURATION, arm=None,
              branch=DEFAULT_BRANCH, t_ramp=DEFAULT_RAMP) -> Trajectory:
    """Sample ``spec`` with the smooth start and map it to joint space (see module docstring)."""
    if dt <= 0:
        raise ValueError('dt must be positive')
    n = int(round(duration / dt))
    if n < 2:
        raise ValueError('duration must cover at least two samples')
    t = np.arange(n) * dt
    omega = 2.0 * math.pi / spec.period
    phi, dphi, ddphi = ramp_phase(t, omega, t_ramp)
    (a, b), (da, db), (dda, ddb) = _shape(spec, phi)
    c, e1, e2 = (np.asarray(v, dtype=float) for v in (spec.centre, spec.e1, spec.e2))
    x = c + a[:, None] * e1 + b[:, None] * e2
    xp = da[:, None] * e1 + db[:, None] * e2                  # dx/dphi
    xpp = dda[:, None] * e1 + ddb[:, None] * e2
    dx = xp * dphi[:, None]
    ddx = xpp * (dphi ** 2)[:, None] + xp * ddphi[:, None]

    dh, tool, q_min, q_max = kin.resolve(arm)
    q = kin.ik_branch(x, branch, dh, tool)
    J = kin.jacobian(q, dh, tool)
    dq = np.linalg.solve(J, dx[..., None])[..., 0]
    dJ = kin.jacobian_dot(q, dq, dh, tool)
    ddq = np.linalg.solve(J, (ddx - np.einsum('...ij,...j->...i', dJ, dq))[..., None])[..., 0]

    # distance from the singular sets, for the record
    geo = kin._Geo(dh, tool)
    beta = kin.wrap_angle(q[:, 2] + geo.off[2] + geo.phi3)
    min_elbow = float(np.degrees(np.min(np.minimum(np.abs(beta), math.pi - np.abs(beta)))))
    min_axis = float(np.min(np.hypot(x[:, 0] - geo.a0, x[:, 1])))
    meta = {'path': spec, 'branch': branch, 't_ramp': t_ramp, 'omega': omega,
            'min_elbow_deg': min_elbow, 'min_axis_dist_m': min_axis,
            'within_limits': bool(np.all(kin.within_limits(q, q_min, q_max)))}
    return Trajectory(name, t, q, dq, ddq, x, dx, ddx, meta)


def circle(dt=DEFAULT_DT, duration=DEFAULT_DURATION, arm=None, *, centre=None, radius=None,
           period=None, branch=DEFAULT_BRANCH, t_ramp=DEFAULT_RAMP) -> Trajectory:
    """The tuning trajectory: :data:`CIRCLE` (override ``centre``, ``radius``, ``period``)."""
    spec = CIRCLE
    spec = PathSpec(spec.kind, tuple(centre) if centre is not None else spec.centre, spec.e1,
                    spec.e2, (radius,) if radius is not None else spec.size,
                    period if period is not None else spec.period)
    return from_path(spec, 'circle', dt, duration, arm, branch, t_ramp)


def figure_eight(dt=DEFAULT_DT, duration=DEFAULT_DURATION, arm=None, *, centre=None, size=None,
                 period=None, branch=DEFAULT_BRANCH, t_ramp=DEFAULT_RAMP) -> Trajectory:
    """The "different trajectory": :data:`FIGURE_EIGHT` (override ``centre``, ``size=(A, B)``,
    ``period``)."""
    spec = FIGURE_EIGHT
    spec = PathSpec(spec.kind, tuple(centre) if centre is not None else spec.centre, spec.e1,
                    spec.e2, tuple(size) if size is not None else spec.size,
                    period if period is not None else spec.period)
    return from_path(spec, 'figure_eight', dt, duration, arm, branch, t_ramp)


TRAJECTORIES = {'circle': circle, 'figure_eight': figure_eight}


def trajectory_names():
    return tuple(TRAJECTORIES)


def get_trajectory(name, dt=DEFAULT_DT, duration=DEFAULT_DURATION, arm=None, **kw) -> Trajectory:
    """Registry look-up: ``get_trajectory('circle')`` / ``get_trajectory('figure_eight', dt=...)``."""
    try:
        fn = TRAJECTORIES[name]
    except KeyError:
        raise ValueError(f'unknown trajectory {name!r}; expected one of {trajectory_names()}') from None
    return fn(dt=dt, duration=duration, arm=arm, **kw)
