"""Closed-form kinematics of the RX-60 wrist centre (first three joints), numpy, batched.

Conventions
-----------
Modified (Craig) Denavit-Hartenberg.  A D-H table ``dh`` is a ``(3, 4)`` array, one row per
joint, ``[alpha_prev, a_prev, d, theta_offset]`` (rad, m); joint ``i`` has
``theta_i = q_i + theta_offset_i`` and the link transform

    T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i).

``tool = (alpha_prev, a_prev, d)`` places the wrist-centre frame on frame 3 the same way (theta = 0).
The RX-60 defaults (spec section 1) are :data:`RX60_DH` / :data:`RX60_TOOL`: at ``q = 0`` the arm
stands upright, the wrist centre is at ``(0, 0.049, 0.341 + 0.29 + 0.31)``; joint axis z1 is +z
world, z2 = z3 = +y world at q1 = 0 (so q2 > 0 leans the arm towards +x), and the 0.049 m shoulder
offset lies along z2.

Every function takes either a D-H table and a tool triple, or an ``Arm``-like object (anything
with ``.dh`` and ``.tool``; ``.q_min`` / ``.q_max`` are used for joint-limit flags when present) in
place of ``dh``:  ``fk(q)``, ``fk(q, RX60_DH, RX60_TOOL)`` and ``fk(q, arm)`` all work.

Arrays are batch-leading: ``q`` and ``x`` are ``(..., 3)``; Jacobians ``(..., 3, 3)``.

Inverse kinematics and branches
-------------------------------
:func:`ik` returns all four solutions of the wrist-centre position, shape ``(..., 4, 3)``, in the
order of :data:`BRANCHES`:

    index 0 ``'left_up'``   index 1 ``'left_down'``   index 2 ``'right_up'``   index 3 ``'right_down'``

* shoulder ``left`` / ``right`` (PUMA "lefty" / "righty"): looking from the base axis towards the
  wrist centre, the shoulder offset (the upper arm) sits on the left / right of the base axis.
  For the RX-60 (offset along +y1 at 0.049 m) ``left`` is the *forward* reach: joint 1's x-axis
  points towards the target, the arm leans over towards it (this is the branch that contains the
  upright ``q = 0`` and small ``q2 > 0``); ``right`` is the *backward* reach: q1 turned by about
  180 deg and the arm leaning back over the shoulder.
* elbow ``up`` / ``down``: in the vertical arm plane, the elbow lies above / below the line from
  the shoulder (joint-2 axis) to the wrist centre (strictly: on the counter-clockwise side of that
  line when the horizontal axis points towards the target).  For the RX-60 ``left_up`` has
  ``q3 > 0`` and ``left_down`` ``q3 < 0``.

Angles are returned wrapped into ``(-pi, pi]``.  The RX-60's joint-1 range (+-160 deg) is smaller
than a full turn, so no other 2*pi-equivalent solution exists inside the limits.

Singular / limiting sets (where branches meet): the wrist centre on the inner cylinder of radius
|shoulder offset| around the base axis (``left`` meets ``right``), and the elbow fully stretched or
fully folded (``up`` meets ``down``).  Points strictly inside that cylinder, or farther than
``a2 + l3`` / nearer than ``|a2 - l3|`` from the shoulder, raise :class:`UnreachableError`.

The closed form handles the PUMA-like family (``alpha_0 = 0``, ``alpha_1 = +-90 deg``,
``alpha_2 = 0``, any ``a_0, a_1, a_2, d_1, d_2, d_3``, any tool triple); anything else raises
``ValueError``.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    'RX60_DH', 'RX60_TOOL', 'RX60_Q_MIN', 'RX60_Q_MAX', 'RX60_DQ_MAX', 'BRANCHES',
    'UnreachableError', 'resolve', 'fk', 'fk_frames', 'ik', 'ik_branch', 'is_reachable',
    'closest_branch', 'select_branch', 'branch_index', 'branch_name', 'within_limits',
    'jacobian', 'jacobian_dot', 'wrap_angle',
]

_DEG = math.pi / 180.0

#: RX-60 modified D-H table, rows ``[alpha_prev, a_prev, d, theta_offset]`` (rad, m), spec section 1.
RX60_DH = np.array([
    [0.0, 0.0, 0.341, 0.0],
    [-90.0 * _DEG, 0.0, 0.0, -90.0 * _DEG],
    [0.0, 0.29, 0.049, 90.0 * _DEG],
])
RX60_DH.setflags(write=False)
#: RX-60 wrist-centre frame on frame 3: ``(alpha_prev, a_prev, d)``.
RX60_TOOL = (90.0 * _DEG, 0.0, 0.31)
#: RX-60 joint limits (manual), rad.
RX60_Q_MAX = np.array([160.0, 127.5, 134.5]) * _DEG
RX60_Q_MIN = -RX60_Q_MAX
#: RX-60 nominal joint speeds (manual), rad/s.
RX60_DQ_MAX = np.array([287.0, 287.0, 319.0]) * _DEG
for _a in (RX60_Q_MAX, RX60_Q_MIN, RX60_DQ_MAX):
    _a.setflags(write=False)

#: Branch order of :func:`ik` (see module docstring).
BRANCHES = ('left_up', 'left_down', 'right_up', 'right_down')

_ANGLE_TOL = 1e-9          # tolerance on the alpha structure of the D-H table
_REACH_TOL = 1e-12         # relative tolerance on the reachability tests (points on the boundary)


class UnreachableError(ValueError):
    """A wrist-centre position lies outside the workspace of the three-joint arm."""


# ----------------------------------------------------------------------------------------------
# geometry plumbing
# ----------------------------------------------------------------------------------------------
def resolve(dh=None, tool=None):
    """Return ``(dh (3,4) float array, tool (3,) float array, q_min, q_max)``.

    ``dh`` may be ``None`` (RX-60 defaults), a ``(3, 4)`` array, or an ``Arm``-like object with
    ``.dh`` / ``.tool`` (and optionally ``.q_min`` / ``.q_max``).  Limits default to the RX-60's.
    """
    q_min, q_max = RX60_Q_MIN, RX60_Q_MAX
    if dh is None:
        dh = RX60_DH
    elif hasattr(dh, 'dh'):
        arm = dh
        if tool is None:
            tool = getattr(arm, 'tool', None)
        if getattr(arm, 'q_min', None) is not None:
            q_min = np.asarray(arm.q_min, dtype=float)
        if getattr(arm, 'q_max', None) is not None:
            q_max = np.asarray(arm.q_max, dtype=float)
        dh = arm.dh
    if tool is None:
        tool = RX60_TOOL
    dh = np.asarray(dh, dtype=float)
    tool = np.asarray(tool, dtype=float).reshape(-1)
    if dh.shape != (3, 4):
        raise ValueError(f'D-H table must have shape (3, 4), got {dh.shape}')
    if tool.shape != (3,):
        raise ValueError(f'tool must be (alpha_prev, a_prev, d), got shape {tool.shape}')
    return dh, tool, q_min, q_max


def wrap_angle(a):
    """Wrap angles into ``(-pi, pi]``."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _link(alpha, a, theta, d):
    """Modified D-H transform(s) Rx(alpha) Tx(a) Rz(theta) Tz(d); ``theta`` array -> (..., 4, 4)."""
    theta = np.asarray(theta, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    T = np.zeros(theta.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st
    T[..., 0, 3] = a
    T[..., 1, 0] = st * ca
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -sa
    T[..., 1, 3] = -sa * d
    T[..., 2, 0] = st * sa
    T[..., 2, 1] = ct * sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = ca * d
    T[..., 3, 3] = 1.0
    return T


def fk_frames(q, dh=None, tool=None):
    """Homogeneous transforms of frames 1, 2, 3 and the wrist-centre frame.

    Returns a list of four ``(..., 4, 4)`` arrays ``[T01, T02, T03, T0w]``.
    """
    dh, tool, _, _ = resolve(dh, tool)
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (3,):
        raise ValueError(f'q must have shape (..., 3), got {q.shape}')
    frames = []
    T = None
    for i in range(3):
        alpha, a, d, off = dh[i]
        Ti = _link(alpha, a, q[..., i] + off, d)
        T = Ti if T is None else T @ Ti
        frames.append(T)
    Tt = _link(tool[0], tool[1], np.zeros(q.shape[:-1]), tool[2])
    frames.append(T @ Tt)
    return frames


def fk(q, dh=None, tool=None):
    """Wrist-centre position in the base frame, ``(..., 3) -> (..., 3)`` (m)."""
    return fk_frames(q, dh, tool)[-1][..., :3, 3]


# ----------------------------------------------------------------------------------------------
# inverse kinematics
# ----------------------------------------------------------------------------------------------
class _Geo:
    """Scalar parameters of the PUMA-like closed form, derived from a D-H table and tool."""

    def __init__(self, dh, tool):
        al0, a0, d1, o1 = dh[0]
        al1, a1, d2, o2 = dh[1]
        al2, a2, d3, o3 = dh[2]
        alt, at, dt = tool
        if abs(math.sin(al0)) > _ANGLE_TOL or math.cos(al0) < 0:
            raise ValueError('closed-form IK needs alpha_0 = 0')
        if abs(abs(math.sin(al1)) - 1.0) > _ANGLE_TOL:
            raise ValueError('closed-form IK needs alpha_1 = +-90 deg')
        if abs(math.sin(al2)) > _ANGLE_TOL or math.cos(al2) < 0:
            raise ValueError('closed-form IK needs alpha_2 = 0 (joint 2 and 3 axes parallel)')
        self.a0, self.d1, self.a1, self.a2 = a0, d1, a1, a2
        self.off = np.array([o1, o2, o3])
        self.s1 = 1.0 if math.sin(al1) > 0 else -1.0
        # wrist centre in frame 3: Rx(alt) Tx(at) Tz(dt) applied to the origin
        w3x, w3y, w3z = at, -math.sin(alt) * dt, math.cos(alt) * dt
        self.l3 = math.hypot(w3x, w3y)
        self.phi3 = math.atan2(w3y, w3x)
        # offset of the arm plane along the joint-2 axis
        self.h = d2 + d3 + w3z
        # lateral coordinate of the arm plane along y1
        self.ell = -self.s1 * self.h
        if a2 * self.l3 <= 0.0:
            raise ValueError('closed-form IK needs a2 > 0 and a non-zero forearm length')
        # shoulder sign of the 'left' branch: offset on the left when looking at the target
        self.sig_left = 1.0 if self.ell >= 0.0 else -1.0
        self.r_out = a2 + self.l3
        self.r_in = abs(a2 - self.l3)


def _planar(x, geo):
    """Horizontal distance^2 from the base axis and the vertical coordinate, with the tolerances."""
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (3,):
        raise ValueError(f'x must have shape (..., 3), got {x.shape}')
    u = x[..., 0] - geo.a0
    v = x[..., 1]
    rho2 = u * u + v * v
    return x, u, v, rho2


def _reach_masks(x, geo):
    """Per shoulder side (index 0: ``left``, 1: ``right``) masks ``(..., 2)`` of points inside
    the offset cylinder, too far from and too near to the shoulder."""
    x, u, v, rho2 = _planar(x, geo)
    scale = geo.r_out + abs(geo.h) + abs(geo.a1) + 1.0
    tol = _REACH_TOL * scale * scale
    R2 = rho2 - geo.ell ** 2
    inner = R2 < -tol
    R = np.sqrt(np.maximum(R2, 0.0))
    Y = geo.s1 * (x[..., 2] - geo.d1)
    D2 = np.stack([(s * geo.sig_left * R - geo.a1) ** 2 + Y * Y for s in (1.0, -1.0)], axis=-1)
    too_far = D2 > geo.r_out ** 2 + tol
    too_near = D2 < geo.r_in ** 2 - tol
    return np.broadcast_to(inner[..., None], too_far.shape), too_far, too_near


def is_reachable(x, dh=None, tool=None, *, all_branches=False):
    """Boolean mask ``(...)``: wrist-centre positions with at least one IK branch (with all four
    if ``all_branches``; the same thing for the RX-60, whose shoulder has no forward offset a1)."""
    dh, tool, _, _ = resolve(dh, tool)
    geo = _Geo(dh, tool)
    inner, far, near = _reach_masks(x, geo)
    ok = ~(inner | far | near)
    return np.all(ok, axis=-1) if all_branches else np.any(ok, axis=-1)


def ik(x, dh=None, tool=None, *, unreachable='raise', return_mask=False, q_min=None, q_max=None):
    """All four closed-form solutions for the wrist-centre position ``x`` ``(..., 3)``.

    Returns ``q`` of shape ``(..., 4, 3)`` in the branch order :data:`BRANCHES`.

    ``unreachable='raise'`` (default) raises :class:`UnreachableError` if any point is outside the
    workspace (no branch reaches it); ``'nan'`` fills those points' solutions with NaN instead.
    Branches that do not exist for a reachable point (only possible with a forward shoulder
    offset a1 != 0, not on the RX-60) are NaN.
    ``return_mask=True`` also returns a boolean ``(..., 4)`` mask of the solutions inside the
    joint limits (``q_min``/``q_max`` or the arm's or the RX-60's; NaN solutions are False).
    """
    dh, tool, qmn, qmx = resolve(dh, tool)
    if q_min is not None:
        qmn = np.asarray(q_min, dtype=float)
    if q_max is not None:
        qmx = np.asarray(q_max, dtype=float)
    if unreachable not in ('raise', 'nan'):
        raise ValueError("unreachable must be 'raise' or 'nan'")
    geo = _Geo(dh, tool)
    x, u, v, rho2 = _planar(x, geo)
    inner, far, near = _reach_masks(x, geo)
    side_bad = inner | far | near                     # (..., 2)
    bad = np.all(side_bad, axis=-1)
    if unreachable == 'raise' and np.any(bad):
        k = int(np.flatnonzero(np.ravel(bad))[0])
        xb = x.reshape(-1, 3)[k]
        if inner.reshape(-1, 2)[k, 0]:
            why = 'inside the cylinder of radius %.4g m (shoulder offset) around the base axis' % abs(geo.h)
        elif far.reshape(-1, 2)[k].any():
            why = 'farther than %.4g m from the shoulder' % geo.r_out
        else:
            why = 'nearer than %.4g m to the shoulder' % geo.r_in
        raise UnreachableError(f'{int(np.count_nonzero(bad))} point(s) unreachable, e.g. x = '
                               f'{np.array2string(xb, precision=6)}: {why}')
    R = np.sqrt(np.maximum(rho2 - geo.ell ** 2, 0.0))
    Y = geo.s1 * (x[..., 2] - geo.d1)
    atan_uv = np.arctan2(v, u)
    out = np.empty(x.shape[:-1] + (4, 3))
    for bi, (sig_rel, elbow) in enumerate(((1, 'up'), (1, 'down'), (-1, 'up'), (-1, 'down'))):
        sig = sig_rel * geo.sig_left          # +1: joint-1 x axis towards the target
        Rs = sig * R
        th1 = atan_uv - np.arctan2(geo.ell, Rs)
        X = Rs - geo.a1
        c = (X * X + Y * Y - geo.a2 ** 2 - geo.l3 ** 2) / (2.0 * geo.a2 * geo.l3)
        c = np.clip(c, -1.0, 1.0)
        # elbow up  <=>  sig * s1 * sin(beta) < 0
        eps = -sig * geo.s1 if elbow == 'up' else sig * geo.s1
        beta = eps * np.arccos(c)
        th2 = np.arctan2(Y, X) - np.arctan2(geo.l3 * np.sin(beta), geo.a2 + geo.l3 * np.cos(beta))
        th3 = beta - geo.phi3
        out[..., bi, 0] = th1 - geo.off[0]
        out[..., bi, 1] = th2 - geo.off[1]
        out[..., bi, 2] = th3 - geo.off[2]
    out = wrap_angle(out)
    if np.any(side_bad):
        out[np.repeat(side_bad, 2, axis=-1)] = np.nan
    if return_mask:
        return out, within_limits(out, qmn, qmx)
    return out


def within_limits(q, q_min=None, q_max=None):
    """Boolean ``(...)``: every joint of ``q`` ``(..., 3)`` inside ``[q_min, q_max]`` (NaN -> False)."""
    q = np.asarray(q, dtype=float)
    q_min = RX60_Q_MIN if q_min is None else np.asarray(q_min, dtype=float)
    q_max = RX60_Q_MAX if q_max is None else np.asarray(q_max, dtype=float)
    with np.errstate(invalid='ignore'):
        return np.all((q >= q_min) & (q <= q_max), axis=-1)


def _branch_to_index(branch):
    if isinstance(branch, str):
        try:
            return BRANCHES.index(branch)
        except ValueError:
            raise ValueError(f'unknown branch {branch!r}; expected one of {BRANCHES}') from None
    b = int(branch)
    if not 0 <= b < 4:
        raise ValueError(f'branch index must be 0..3, got {branch}')
    return b


def select_branch(solutions, branch):
    """Pick one branch (name or index) of :func:`ik` output ``(..., 4, 3) -> (..., 3)``."""
    return np.asarray(solutions)[..., _branch_to_index(branch), :]


def ik_branch(x, branch='left_up', dh=None, tool=None, **kw):
    """The IK solution on one named (or indexed) branch, ``(..., 3) -> (..., 3)``."""
    return select_branch(ik(x, dh, tool, **kw), branch)


def closest_branch(solutions, q_ref, *, return_index=False):
    """Solution of ``solutions`` ``(..., 4, 3)`` nearest to ``q_ref`` ``(..., 3)``.

    Distance: Euclidean norm of the joint differences wrapped into (-pi, pi]; NaN solutions are
    never chosen.  Returns ``(..., 3)`` (and the branch index ``(...)`` if ``return_index``).
    """
    sol = np.asarray(solutions, dtype=float)
    q_ref = np.asarray(q_ref, dtype=float)
    d = np.linalg.norm(wrap_angle(sol - q_ref[..., None, :]), axis=-1)
    d = np.where(np.isnan(d), np.inf, d)
    idx = np.argmin(d, axis=-1)
    best = np.take_along_axis(sol, idx[..., None, None], axis=-2)[..., 0, :]
    return (best, idx) if return_index else best


def branch_index(q, dh=None, tool=None):
    """Branch index ``(...)`` (into :data:`BRANCHES`) of joint configurations ``q`` ``(..., 3)``.

    On the singular sets, where two branches coincide, either index may be returned.
    """
    dh, tool, _, _ = resolve(dh, tool)
    geo = _Geo(dh, tool)
    q = np.asarray(q, dtype=float)
    th2 = q[..., 1] + geo.off[1]
    beta = q[..., 2] + geo.off[2] + geo.phi3
    Rs = geo.a1 + geo.a2 * np.cos(th2) + geo.l3 * np.cos(th2 + beta)
    sig = np.where(Rs >= 0.0, 1.0, -1.0)
    left = sig * geo.sig_left > 0
    up = sig * geo.s1 * np.sin(beta) < 0
    return np.where(left, 0, 2) + np.where(up, 0, 1)


def branch_name(q, dh=None, tool=None):
    """Branch name of a single configuration ``q`` (3,)."""
    return BRANCHES[int(branch_index(q, dh, tool))]


# ----------------------------------------------------------------------------------------------
# Jacobian
# ----------------------------------------------------------------------------------------------
def _axes_origins(q, dh, tool):
    frames = fk_frames(q, dh, tool)
    z = np.stack([T[..., :3, 2] for T in frames[:3]], axis=-1)      # (..., 3, 3), column i: z_i
    o = np.stack([T[..., :3, 3] for T in frames[:3]], axis=-1)      # column i: origin of frame i
    p = frames[3][..., :3, 3]
    return z, o, p


def jacobian(q, dh=None, tool=None):
    """Linear-velocity Jacobian of the wrist centre, ``dx = J(q) dq``; ``(..., 3) -> (..., 3, 3)``.

    Geometric form: column i is ``z_i x (p - o_i)`` (all joints revolute).
    """
    dh, tool, _, _ = resolve(dh, tool)
    z, o, p = _axes_origins(q, dh, tool)
    return np.cross(z, p[..., :, None] - o, axis=-2)


def jacobian_dot(q, dq, dh=None, tool=None):
    """Time derivative of :func:`jacobian` along ``dq``: ``dJ/dt``, ``(..., 3, 3)``.

    ``ddx = J ddq + jacobian_dot(q, dq) dq``.  Column i:
    ``(w_i x z_i) x (p - o_i) + z_i x (v_p - v_oi)`` with ``w_i = sum_{j<=i} dq_j z_j``.
    """
    dh, tool, _, _ = resolve(dh, tool)
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    z, o, p = _axes_origins(q, dh, tool)
    J = np.cross(z, p[..., :, None] - o, axis=-2)
    vp = np.einsum('...ij,...j->...i', J, dq)
    cols = []
    for i in range(3):
        zi = z[..., :, i]
        w = sum(dq[..., j, None] * z[..., :, j] for j in range(i + 1))
        v_oi = np.zeros_like(vp)
        for j in range(i):
            v_oi = v_oi + dq[..., j, None] * np.cross(z[..., :, j], o[..., :, i] - o[..., :, j])
        dzi = np.cross(w, zi)
        cols.append(np.cross(dzi, p - o[..., :, i]) + np.cross(zi, vp - v_oi))
    return np.stack(cols, axis=-1)
