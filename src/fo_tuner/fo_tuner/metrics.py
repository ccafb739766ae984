"""Tracking metrics of one closed-loop episode, and the penalty cost of a diverged candidate.

Definitions (docs/ARCHITECTURE.md, "Episode semantics"; t_k = k dt, e = q_ref - q in rad, u the
control torque in N m, N samples):

* ``ITAE = sum_i sum_k t_k |e_ik| dt``  (paper Eq. 29, summed over the three joints)
* ``IAE  = sum_i sum_k |e_ik| dt``
* ``ISE  = sum_i sum_k e_ik^2 dt``
* ``ITSE = sum_i sum_k t_k e_ik^2 dt``
* ``MAE_i = (1/N) sum_k |e_ik|``       (paper Eq. 30, per joint, rad)
* ``RMS_i = sqrt((1/N) sum_k u_ik^2)``  (RMS of the control signal per joint, paper Table 3)

Every integral is the left rectangle rule on the 1 ms grid, accumulated *sequentially* over k
(a running sum, as the engine does step by step; ``numpy.cumsum`` has the same order), then
multiplied by dt; the per-joint values are added in joint order 1, 2, 3. So the engine, the plain
path and :func:`series_metrics` on a recorded series give the same bits.

Diverged candidates
-------------------
A lane diverges when its control torque or its state is not finite, or a joint speed exceeds the
bound (10x the joint's nominal speed limit by default). Its metrics stop accumulating there (the
values returned are those of the completed part, MAE and RMS over the completed samples; they
are never NaN, but may be +inf when a huge yet finite torque overflowed its square) and its
**cost** is the finite penalty

    PENALTY = PENALTY_BASE * (1 + fraction of the episode not completed),  PENALTY_BASE = 1e6

so a candidate that survives longer ranks better than one that blows up early, and every diverged
candidate ranks behind every candidate that completes (a completed candidate's ITAE on the RX-60
paths is O(1..1e3); no completed cost can exceed PENALTY_BASE because completed costs are clipped
to it, see :func:`cost_from_sums`). No NaN or inf ever reaches an optimiser.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "PENALTY_BASE", "OBJECTIVES", "METRIC_NAMES", "NSUMS",
    "S_ITAE", "S_IAE", "S_ISE", "S_ITSE", "S_U2",
    "penalty", "finalize", "cost_from_sums", "series_metrics",
    "itae", "iae", "ise", "itse", "mae", "rms",
]

#: Base of the divergence penalty; see the module docstring.
PENALTY_BASE = 1.0e6

#: Objectives a tuner may minimise (names of scalar metrics).
OBJECTIVES = ("itae", "iae", "ise", "itse")

#: Scalar metrics (summed over joints) reported by :func:`finalize`.
METRIC_NAMES = ("itae", "iae", "ise", "itse")

# Rows of the running-sum array ``sums`` (shape (NSUMS, 3, B), lanes-last) kept by the kernels:
S_ITAE, S_IAE, S_ISE, S_ITSE, S_U2 = 0, 1, 2, 3, 4
#: Number of running sums per joint and lane. S_IAE (sum |e|) also gives MAE.
NSUMS = 5


def penalty(steps_completed, n_steps):
    """PENALTY_BASE * (1 + fraction of the episode not completed); array or scalar."""
    done = np.asarray(steps_completed, dtype=np.float64)
    return PENALTY_BASE * (1.0 + (float(n_steps) - done) / float(n_steps))


def finalize(sums, steps_completed, diverged, n_steps, dt):
    """Turn the kernels' running sums into metrics (batch-leading arrays).

    sums: (NSUMS, 3, B) lanes-last running sums; steps_completed: (B,) samples accumulated;
    diverged: (B,) bool; n_steps: episode length N; dt: step.
    Returns a dict: per-joint ``*_joint`` (B, 3), totals ``itae, iae, ise, itse`` (B,),
    ``mae`` (B, 3), ``rms_torque`` (B, 3), ``diverged`` (B,), ``steps_completed`` (B,) and
    ``penalty`` (B,) (the penalty a diverged lane costs; PENALTY_BASE*(1+...) for all lanes).
    """
    sums = np.asarray(sums, dtype=np.float64)
    nd = np.asarray(steps_completed, dtype=np.float64)
    out = {}
    for name, row in (("itae", S_ITAE), ("iae", S_IAE), ("ise", S_ISE), ("itse", S_ITSE)):
        pj = (sums[row] * dt).T                     # (B, 3)
        out[name + "_joint"] = pj
        out[name] = (pj[:, 0] + pj[:, 1]) + pj[:, 2]
    denom = np.maximum(nd, 1.0)
    out["mae"] = (sums[S_IAE] / denom).T
    out["rms_torque"] = np.sqrt(sums[S_U2] / denom).T
    out["diverged"] = np.asarray(diverged, dtype=bool)
    out["steps_completed"] = nd.astype(np.int64)
    out["penalty"] = penalty(nd, n_steps)
    return out


def cost_from_sums(metrics, objective="itae"):
    """Cost per lane: the objective for completed lanes (clipped to PENALTY_BASE), else penalty."""
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; choose one of {OBJECTIVES}")
    val = np.asarray(metrics[objective], dtype=np.float64)
    ok = ~np.asarray(metrics["diverged"], dtype=bool) & np.isfinite(val)
    return np.where(ok, np.minimum(val, PENALTY_BASE), metrics["penalty"])


# ----------------------------------------------------------------------------------------------
# Metrics of recorded series (batch-leading: t (N,), e and u (..., N, 3)), for tests, reports and
# the ROS graph path. Sequential sums (cumsum) so they equal the engine's running sums.

def _seqsum(x, axis=-2):
    x = np.asarray(x, dtype=np.float64)
    if x.shape[axis] == 0:
        return np.zeros(np.delete(np.array(x.shape), axis % x.ndim))
    return np.take(np.cumsum(x, axis=axis), -1, axis=axis)


def _tcol(t):
    return np.asarray(t, dtype=np.float64)[:, None]


def itae(t, e, dt):
    """Eq. 29: sum over joints of sum_k t_k |e_k| dt. e: (..., N, 3)."""
    pj = _seqsum(_tcol(t) * np.abs(e)) * dt
    return (pj[..., 0] + pj[..., 1]) + pj[..., 2]


def iae(e, dt):
    pj = _seqsum(np.abs(e)) * dt
    return (pj[..., 0] + pj[..., 1]) + pj[..., 2]


def ise(e, dt):
    e = np.asarray(e, dtype=np.float64)
    pj = _seqsum(e * e) * dt
    return (pj[..., 0] + pj[..., 1]) + pj[..., 2]


def itse(t, e, dt):
    e = np.asarray(e, dtype=np.float64)
    pj = _seqsum(_tcol(t) * (e * e)) * dt
    return (pj[..., 0] + pj[..., 1]) + pj[..., 2]


def mae(e):
    """Eq. 30 per joint: mean_k |e_ik|; (..., 3)."""
    e = np.asarray(e, dtype=np.float64)
    return _seqsum(np.abs(e)) / e.shape[-2]


def rms(u):
    """RMS per joint of the control signal: sqrt(mean_k u_ik^2); (..., 3)."""
    u = np.asarray(u, dtype=np.float64)
    return np.sqrt(_seqsum(u * u) / u.shape[-2])


def series_metrics(t, e, u, dt):
    """All metrics of one recorded, completed episode (e, u: (N, 3) or (B, N, 3))."""
    e = np.asarray(e, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    tc = _tcol(t)
    ae = np.abs(e)
    e2 = e * e
    out = {}
    for name, x in (("itae", tc * ae), ("iae", ae), ("ise", e2), ("itse", tc * e2)):
        pj = _seqsum(x) * dt
        out[name + "_joint"] = pj
        out[name] = (pj[..., 0] + pj[..., 1]) + pj[..., 2]
    n = e.shape[-2]
    out["mae"] = _seqsum(ae) / n
    out["rms_torque"] = np.sqrt(_seqsum(u * u) / n)
    return out
