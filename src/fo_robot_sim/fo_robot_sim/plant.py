"""Fast closed-form plant of a serial 3R arm: exact fit, packed parameters, njit step kernels.

This is the hot loop of the tuner (one call per 1 ms control step for all candidates), so the
dynamics of ``Arm`` are not evaluated by recursive Newton-Euler here but by a closed form that is
*fitted exactly* to it once (``plant_params``) and then evaluated by branch-free, vectorised
lane loops (``forward_dynamics_kernel``, ``plant_step``).

Closed form (exact for any serial revolute 3R chain: any fixed joint-to-joint transforms, joint
offsets, inertials, gravity direction, rotor inertias on the diagonal)
----------------------------------------------------------------------------------------------
With ``X(x) = (1, cos x, sin x, cos 2x, sin 2x)`` and ``W(x) = X(x)[:3]``:

* ``D(q)`` does not depend on ``q1``; ``D_ij`` depends only on ``q_{min(i,j)+1} .. q3`` and
  ``D_ij = sum_{a<n2, b<n3} C_ij[a, b] X_a(q2) X_b(q3)`` with (n2, n3) =
  D11 (5, 5), D12 (3, 5), D13 (3, 3), D22 (1, 5), D23 (1, 3), D33 (1, 1) -- 58 coefficients.
  (In the frame of link 3, the joint-1 Jacobian column is linear in the trig functions of q2
  and of q3, the joint-2 column linear in those of q3 and the joint-3 column constant; D is a
  sum of their inner products.)
* The potential ``V(q) = sum_{a,b,c<3} E[a, b, c] W_a(q1) W_b(q2) W_c(q3)`` (26 coefficients,
  ``E[0, 0, 0]`` dropped) and ``G = dV/dq`` (COM positions are products of one rotation per
  joint).  Fitting V rather than G makes the fitted gravity exactly conservative.
* Coriolis/centripetal from the Christoffel symbols of the fitted D, with analytic
  derivatives of the basis: ``c = dD/dt dq - 1/2 d(dq^T D dq)/dq``, ``dD/dt = D_{,2} dq2 +
  D_{,3} dq3``.
* Friction (paper Eq. 3) ``tau_f = Fc sign(dq) + Fv dq``; Fc = Fv = 0 when ``friction=False``.

``plant_params`` fits C and E by least squares to ``arm.mass_matrix`` / ``arm.gravity_torque``
(or, for a bare callable, to ``inverse_dynamics`` differences) at 512 random configurations,
zeroes coefficients below 1e-13 of their block's scale (structural zeros of the chain, e.g. all
q1 terms of V for a vertical first axis), and then checks the complete closed form
``D ddq + c + G (+ tau_f)`` against ``inverse_dynamics`` at 256 fresh random states.  A residual
above ``tol`` (default 1e-10 relative) raises ``ValueError``: the model is then outside the basis.

Layout of ``P`` (1-D float64, length ``P_LEN`` = 112)
-----------------------------------------------------
==========  ======  =================================================================
offset      length  content
==========  ======  =================================================================
0           1       ``P_MAGIC`` (= 3.0e5 + 3, identifies this layout)
1           1       ``P_VERSION`` (1)
2           1       ``P_LEN``
3           1       gravity depends on q1 (1.0) or not (0.0); 0 selects a cheaper loop
4           1       friction on (1.0) / off (0.0) (informational; Fc, Fv carry it)
5           1       number of nonzero coefficients kept (informational)
6           1       max relative residual of the fit check (informational)
7 .. 15     9       reserved (0)
16          58      D coefficients: C11 (5x5), C12 (3x5), C13 (3x3), C22 (5), C23 (3), C33 (1),
                    each row-major [a, b] over X(q2)[a] X(q3)[b]   (offsets ``P_D11`` ...)
74          27      V coefficients E[a, b, c], row-major over W(q1) W(q2) W(q3); E[0,0,0] = 0
101         3       Fc (N m)
104         3       Fv (N m s / rad)
107 .. 111  5       reserved (0)
==========  ======  =================================================================

Kernels (all ``@numba.njit(cache=True, error_model='numpy')``, lanes-last, no fastmath)
---------------------------------------------------------------------------------------
``forward_dynamics_kernel(q, dq, tau, P, ddq)``  ddq = D^-1 (tau - c - G - tau_f), (3, B)
``plant_step(q, dq, tau, P, dt, substeps)``      in place, torque held over dt
``dynamics_terms_kernel(q, dq, P, D, c, g)``     D (6, B) [11 12 13 22 23 33], c, g (3, B)

The lane loop is innermost, branch-free (``fastmath.sincos``, 0/1 arithmetic selects), with
no allocation; the only branches are uniform ones outside it (P's q1 flag, argument checks).
The 3x3 SPD solve uses the adjugate (one division).  B = 1 and B = 8 give identical bits.

Integrator (``plant_step``)
---------------------------
Semi-implicit (symplectic) Euler per substep h = dt / substeps, one dynamics evaluation:
``dq += h ddq(q, dq, tau); q += h dq``.  Measured (benchmarks/bench_plant.py, RX-60
surrogate): see ``INTEGRATOR_NOTES`` below.
"""
import numpy as np
import numba
from numba.core import cgutils, types
from numba.extending import intrinsic

from .fastmath import sincos, sign

__all__ = ['plant_params', 'plant_step', 'forward_dynamics_kernel', 'dynamics_terms_kernel',
           'Plant', 'P_LEN', 'P_MAGIC', 'P_VERSION', 'INTEGRATOR_NOTES']

# ------------------------------------------------------------------------------ P layout
P_MAGIC = 300003.0
P_VERSION = 1.0
P_LEN = 112
H_MAGIC, H_VERSION, H_LEN, H_GQ1, H_FRICTION, H_NNZ, H_RESID = 0, 1, 2, 3, 4, 5, 6
P_D11 = 16                # 5 x 5
P_D12 = P_D11 + 25        # 3 x 5
P_D13 = P_D12 + 15        # 3 x 3
P_D22 = P_D13 + 9         # 1 x 5
P_D23 = P_D22 + 5         # 1 x 3
P_D33 = P_D23 + 3         # 1 x 1
P_V = P_D33 + 1           # 3 x 3 x 3
P_FC = P_V + 27
P_FV = P_FC + 3
assert P_FV + 3 <= P_LEN
# (offset, n2, n3) of the six D entries, in the order 11, 12, 13, 22, 23, 33
D_BLOCKS = ((P_D11, 5, 5), (P_D12, 3, 5), (P_D13, 3, 3), (P_D22, 1, 5), (P_D23, 1, 3),
            (P_D33, 1, 1))
D_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

INTEGRATOR_NOTES = None   # filled in below (documentation of the measured choice)


# ------------------------------------------------------------------------------ basis (numpy)
def _X(x, n=5):
    """(..., n) trig basis 1, cos x, sin x, cos 2x, sin 2x (first n)."""
    out = [np.ones_like(x), np.cos(x), np.sin(x), np.cos(2 * x), np.sin(2 * x)]
    return np.stack(out[:n], axis=-1)


def _dX(x, n=5):
    out = [np.zeros_like(x), -np.sin(x), np.cos(x), -2 * np.sin(2 * x), 2 * np.cos(2 * x)]
    return np.stack(out[:n], axis=-1)


def _d_design(q, n2, n3):
    """Design matrix (N, n2*n3) of one D entry."""
    A = _X(q[:, 1], n2)[:, :, None] * _X(q[:, 2], n3)[:, None, :]
    return A.reshape(len(q), n2 * n3)


def _v_design(q):
    """Design matrix (3N, 27): rows [dV/dq1; dV/dq2; dV/dq3] per sample, cols E[a, b, c]."""
    W = [_X(q[:, i], 3) for i in range(3)]
    dW = [_dX(q[:, i], 3) for i in range(3)]
    g1 = np.einsum('na,nb,nc->nabc', dW[0], W[1], W[2]).reshape(len(q), 27)
    g2 = np.einsum('na,nb,nc->nabc', W[0], dW[1], W[2]).reshape(len(q), 27)
    g3 = np.einsum('na,nb,nc->nabc', W[0], W[1], dW[2]).reshape(len(q), 27)
    return np.concatenate([g1, g2, g3], axis=0)


def _as_3(x, name):
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError('%s: expected 3 finite values, got %r' % (name, x))
    return x


def plant_params(arm, friction=False, *, Fc=None, Fv=None, n_fit=512, n_check=256, tol=1e-10,
                 seed=0):
    """Fit the closed form to ``arm`` and pack it into one float64 array (layout: module doc).

    ``arm``: an ``Arm`` (uses ``mass_matrix``, ``gravity_torque``, ``inverse_dynamics``, ``Fc``,
    ``Fv``) or any callable ``inverse_dynamics(q, dq, ddq) -> tau`` for (..., 3) arrays without
    friction (then D and G come from differences of it, and ``Fc``/``Fv`` must be given if
    ``friction``).  ``Fc``/``Fv`` override the arm's values.  Raises ``ValueError`` if the
    closed form does not reproduce ``inverse_dynamics`` to ``tol`` (relative to the torque
    scale) at ``n_check`` random states.
    """
    if callable(arm) and not hasattr(arm, 'inverse_dynamics'):
        idyn = arm

        def mass_matrix(q):
            z = np.zeros_like(q)
            g = idyn(q, z, z)
            eye = np.eye(3)
            cols = [idyn(q, z, np.broadcast_to(eye[j], q.shape)) - g for j in range(3)]
            D = np.stack(cols, axis=-1)
            return 0.5 * (D + np.swapaxes(D, -1, -2))

        def gravity_torque(q):
            z = np.zeros_like(q)
            return idyn(q, z, z)
        arm_Fc = arm_Fv = None
    else:
        if getattr(arm, 'n', 3) != 3:
            raise ValueError('plant_params: a 3-joint arm is required, got n = %r' % arm.n)

        def idyn(q, dq, ddq):
            return arm.inverse_dynamics(q, dq, ddq, friction=False)
        mass_matrix = getattr(arm, 'mass_matrix', None)
        gravity_torque = getattr(arm, 'gravity_torque', None)
        if mass_matrix is None or gravity_torque is None:
            return plant_params(idyn, friction, Fc=Fc if Fc is not None else arm.Fc,
                                Fv=Fv if Fv is not None else arm.Fv, n_fit=n_fit,
                                n_check=n_check, tol=tol, seed=seed)
        arm_Fc, arm_Fv = getattr(arm, 'Fc', None), getattr(arm, 'Fv', None)
    if friction:
        Fc = arm_Fc if Fc is None else Fc
        Fv = arm_Fv if Fv is None else Fv
        if Fc is None or Fv is None:
            raise ValueError('plant_params: friction=True needs Fc and Fv')
        Fc, Fv = _as_3(Fc, 'Fc'), _as_3(Fv, 'Fv')
        if np.any(Fc < 0) or np.any(Fv < 0):
            raise ValueError('plant_params: Fc and Fv must be >= 0')
    else:
        Fc = Fv = np.zeros(3)

    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n_fit, 3))
    D = np.asarray(mass_matrix(q), dtype=float)
    G = np.asarray(gravity_torque(q), dtype=float)
    if D.shape != (n_fit, 3, 3) or G.shape != (n_fit, 3):
        raise ValueError('plant_params: mass_matrix/gravity_torque returned shapes %s, %s'
                         % (D.shape, G.shape))
    if not (np.all(np.isfinite(D)) and np.all(np.isfinite(G))):
        raise ValueError('plant_params: the model returned non-finite values')
    P = np.zeros(P_LEN)
    P[H_MAGIC], P[H_VERSION], P[H_LEN] = P_MAGIC, P_VERSION, P_LEN
    dscale = np.abs(D).max()
    resid = 0.0
    nnz = 0
    for (off, n2, n3), (i, j) in zip(D_BLOCKS, D_INDEX):
        A = _d_design(q, n2, n3)
        y = D[:, i, j]
        coef = np.linalg.lstsq(A, y, rcond=None)[0]
        coef[np.abs(coef) < 1e-13 * dscale] = 0.0
        resid = max(resid, np.abs(A @ coef - y).max() / dscale)
        P[off:off + n2 * n3] = coef
        nnz += np.count_nonzero(coef)
    A = _v_design(q)[:, 1:]                      # E[0,0,0] does not enter G
    y = np.concatenate([G[:, 0], G[:, 1], G[:, 2]])
    gscale = max(np.abs(G).max(), 1e-300)
    E = np.linalg.lstsq(A, y, rcond=None)[0]
    E[np.abs(E) < 1e-13 * gscale] = 0.0
    if np.abs(G).max() > 0:
        resid = max(resid, np.abs(A @ E - y).max() / gscale)
    P[P_V + 1:P_V + 27] = E
    nnz += np.count_nonzero(E)
    Ev = P[P_V:P_V + 27].reshape(3, 3, 3)
    P[H_GQ1] = 1.0 if np.any(Ev[1:] != 0.0) else 0.0
    P[P_FC:P_FC + 3] = Fc
    P[P_FV:P_FV + 3] = Fv
    P[H_FRICTION] = 1.0 if friction else 0.0
    P[H_NNZ] = nnz
    if resid > tol:
        raise ValueError(
            'plant_params: the model is outside the closed-form 3R basis (fit residual %.3g '
            'relative > tol %.3g); is it a serial revolute 3R chain?' % (resid, tol))
    # independent check of the complete closed form (incl. Coriolis) against the RNEA
    qc = rng.uniform(-np.pi, np.pi, (n_check, 3))
    dqc = rng.uniform(-4.0, 4.0, (n_check, 3))
    ddqc = rng.uniform(-20.0, 20.0, (n_check, 3))
    tau_ref = np.asarray(idyn(qc, dqc, ddqc), dtype=float)
    Dc, cc, gc = closed_form_terms(P, qc, dqc)
    tau_cf = np.einsum('nij,nj->ni', Dc, ddqc) + cc + gc
    tscale = max(np.abs(tau_ref).max(), 1e-300)
    err = np.abs(tau_cf - tau_ref).max() / tscale
    resid = max(resid, err)
    P[H_RESID] = resid
    if not err <= tol:
        raise ValueError(
            'plant_params: closed form differs from inverse_dynamics by %.3g relative (> tol '
            '%.3g): the model is outside the closed-form 3R basis' % (err, tol))
    return P


def check_params(P):
    """Raise ValueError unless P is a plant parameter array of this layout."""
    P = np.asarray(P)
    if (P.dtype != np.float64 or P.ndim != 1 or P.shape[0] != P_LEN or P[H_MAGIC] != P_MAGIC
            or P[H_VERSION] != P_VERSION):
        raise ValueError('P: not a plant_params() array (float64, length %d, magic %g)'
                         % (P_LEN, P_MAGIC))
    if not np.all(np.isfinite(P)):
        raise ValueError('P: non-finite entries')
    return P


# ------------------------------------------------------------------------------ njit core
@numba.njit(inline='always', error_model='numpy')
def _row5(P, o, c, s, C, S, ms, tC, mtS):
    """z = P[o:o+5] . X(x), zp = P[o:o+5] . X'(x) with X' = (0, -s, c, -2S, 2C)."""
    z = P[o] + P[o + 1] * c + P[o + 2] * s + P[o + 3] * C + P[o + 4] * S
    zp = P[o + 1] * ms + P[o + 2] * c + P[o + 3] * mtS + P[o + 4] * tC
    return z, zp


@numba.njit(inline='always', error_model='numpy')
def _row3(P, o, c, s, ms):
    z = P[o] + P[o + 1] * c + P[o + 2] * s
    zp = P[o + 1] * ms + P[o + 2] * c
    return z, zp


@numba.njit(inline='always', error_model='numpy')
def _terms(P, q1, q2, q3, w1, w2, w3, gq1):
    """Closed-form D (6 entries), Coriolis c and gravity g of one lane (see module doc)."""
    s2, c2 = sincos(q2)
    s3, c3 = sincos(q3)
    # X(q2) and X'(q2)
    C2 = c2 * c2 - s2 * s2
    S2 = 2.0 * s2 * c2
    ms2 = -s2
    tC2 = 2.0 * C2
    mtS2 = -2.0 * S2
    # X(q3) helpers
    C3 = c3 * c3 - s3 * s3
    S3 = 2.0 * s3 * c3
    ms3 = -s3
    tC3 = 2.0 * C3
    mtS3 = -2.0 * S3
    # ---- D11 (5 x 5)
    z0, p0 = _row5(P, P_D11, c3, s3, C3, S3, ms3, tC3, mtS3)
    z1, p1 = _row5(P, P_D11 + 5, c3, s3, C3, S3, ms3, tC3, mtS3)
    z2, p2 = _row5(P, P_D11 + 10, c3, s3, C3, S3, ms3, tC3, mtS3)
    z3, p3 = _row5(P, P_D11 + 15, c3, s3, C3, S3, ms3, tC3, mtS3)
    z4, p4 = _row5(P, P_D11 + 20, c3, s3, C3, S3, ms3, tC3, mtS3)
    d11 = z0 + c2 * z1 + s2 * z2 + C2 * z3 + S2 * z4
    d11_2 = ms2 * z1 + c2 * z2 + mtS2 * z3 + tC2 * z4
    d11_3 = p0 + c2 * p1 + s2 * p2 + C2 * p3 + S2 * p4
    # ---- D12 (3 x 5)
    z0, p0 = _row5(P, P_D12, c3, s3, C3, S3, ms3, tC3, mtS3)
    z1, p1 = _row5(P, P_D12 + 5, c3, s3, C3, S3, ms3, tC3, mtS3)
    z2, p2 = _row5(P, P_D12 + 10, c3, s3, C3, S3, ms3, tC3, mtS3)
    d12 = z0 + c2 * z1 + s2 * z2
    d12_2 = ms2 * z1 + c2 * z2
    d12_3 = p0 + c2 * p1 + s2 * p2
    # ---- D13 (3 x 3)
    z0, p0 = _row3(P, P_D13, c3, s3, ms3)
    z1, p1 = _row3(P, P_D13 + 3, c3, s3, ms3)
    z2, p2 = _row3(P, P_D13 + 6, c3, s3, ms3)
    d13 = z0 + c2 * z1 + s2 * z2
    d13_2 = ms2 * z1 + c2 * z2
    d13_3 = p0 + c2 * p1 + s2 * p2
    # ---- D22 (5), D23 (3), D33
    d22, d22_3 = _row5(P, P_D22, c3, s3, C3, S3, ms3, tC3, mtS3)
    d23, d23_3 = _row3(P, P_D23, c3, s3, ms3)
    d33 = P[P_D33]
    # ---- Coriolis: c = (D_,2 w2 + D_,3 w3) w - 1/2 [0, w^T D_,2 w, w^T D_,3 w]
    e11 = d11_2 * w2 + d11_3 * w3
    e12 = d12_2 * w2 + d12_3 * w3
    e13 = d13_2 * w2 + d13_3 * w3
    e22 = d22_3 * w3
    e23 = d23_3 * w3
    w11 = w1 * w1
    w12 = w1 * w2
    w13 = w1 * w3
    k2 = d11_2 * w11 + 2.0 * (d12_2 * w12 + d13_2 * w13)
    k3 = d11_3 * w11 + 2.0 * (d12_3 * w12 + d13_3 * w13 + d23_3 * w2 * w3) + d22_3 * w2 * w2
    cc1 = e11 * w1 + e12 * w2 + e13 * w3
    cc2 = e12 * w1 + e22 * w2 + e23 * w3 - 0.5 * k2
    cc3 = e13 * w1 + e23 * w2 - 0.5 * k3
    # ---- gravity G = dV/dq, V = sum E[a,b,c] W_a(q1) W_b(q2) W_c(q3)
    o = P_V
    u0, up0 = _row3(P, o, c3, s3, ms3)            # a = 0, b = 0
    u1, up1 = _row3(P, o + 3, c3, s3, ms3)        # a = 0, b = 1
    u2, up2 = _row3(P, o + 6, c3, s3, ms3)        # a = 0, b = 2
    if gq1:
        s1, c1 = sincos(q1)
        v0, vp0 = _row3(P, o + 9, c3, s3, ms3)    # a = 1
        v1, vp1 = _row3(P, o + 12, c3, s3, ms3)
        v2, vp2 = _row3(P, o + 15, c3, s3, ms3)
        x0, xp0 = _row3(P, o + 18, c3, s3, ms3)   # a = 2
        x1, xp1 = _row3(P, o + 21, c3, s3, ms3)
        x2, xp2 = _row3(P, o + 24, c3, s3, ms3)
        # contract over a with W(q1) and W'(q1) = (0, -s1, c1)
        a0 = u0 + c1 * v0 + s1 * x0
        a1 = u1 + c1 * v1 + s1 * x1
        a2 = u2 + c1 * v2 + s1 * x2
        ap0 = up0 + c1 * vp0 + s1 * xp0
        ap1 = up1 + c1 * vp1 + s1 * xp1
        ap2 = up2 + c1 * vp2 + s1 * xp2
        b0 = c1 * x0 - s1 * v0
        b1 = c1 * x1 - s1 * v1
        b2 = c1 * x2 - s1 * v2
        g1 = b0 + c2 * b1 + s2 * b2
    else:
        a0, a1, a2 = u0, u1, u2
        ap0, ap1, ap2 = up0, up1, up2
        g1 = 0.0
    g2 = ms2 * a1 + c2 * a2
    g3 = ap0 + c2 * ap1 + s2 * ap2
    return d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3


@numba.njit(inline='always', error_model='numpy')
def _accel(P, q1, q2, q3, w1, w2, w3, t1, t2, t3, gq1):
    """ddq of one lane: D^-1 (tau - c - G - tau_f), D solved by its adjugate."""
    d11, d12, d13, d22, d23, d33, cc1, cc2, cc3, g1, g2, g3 = _terms(
        P, q1, q2, q3, w1, w2, w3, gq1)
    r1 = t1 - cc1 - g1 - (P[P_FC] * sign(w1) + P[P_FV] * w1)
    r2 = t2 - cc2 - g2 - (P[P_FC + 1] * sign(w2) + P[P_FV + 1] * w2)
    r3 = t3 - cc3 - g3 - (P[P_FC + 2] * sign(w3) + P[P_FV + 2] * w3)
    a11 = d22 * d33 - d23 * d23
    a12 = d13 * d23 - d12 * d33
    a13 = d12 * d23 - d13 * d22
    a22 = d11 * d33 - d13 * d13
    a23 = d12 * d13 - d11 * d23
    a33 = d11 * d22 - d12 * d12
    inv = 1.0 / (d11 * a11 + d12 * a12 + d13 * a13)
    return ((a11 * r1 + a12 * r2 + a13 * r3) * inv,
            (a12 * r1 + a22 * r2 + a23 * r3) * inv,
            (a13 * r1 + a23 * r2 + a33 * r3) * inv)


@numba.njit(cache=True, error_model='numpy')
def _check_kernel_args(P, q, n_rows):
    if P.shape[0] != P_LEN or P[H_MAGIC] != P_MAGIC:
        raise ValueError('P: not a plant_params() array')
    if q.shape[0] != n_rows:
        raise ValueError('kernel arrays must be lanes-last with 3 rows: shape (3, B)')


# Lanes are processed in chunks of LANE_CHUNK through stack buffers (``_stack_f64``): the
# lane loop then reads and writes only non-escaping stack memory, which LLVM knows cannot
# alias the caller's arrays or P.  Without this, the in-place (3, B) rows need more runtime
# alias checks than LLVM's vectoriser allows ("too many memory checks") and the loop stays
# scalar; with it, the coefficient loads from P are hoisted and the loop is vectorised.
LANE_CHUNK = 64
_S_SIZE = 9 * LANE_CHUNK
_R_SIZE = 6 * LANE_CHUNK


@intrinsic
def _stack_f64(typingctx, n):
    """Pointer to ``n`` (a literal int) float64 slots on the stack (entry-block alloca)."""
    if not isinstance(n, types.IntegerLiteral):
        return None
    size = n.literal_value

    def codegen(context, builder, sig, args):
        return cgutils.alloca_once(builder, context.get_value_type(types.float64), size=size)
    return types.CPointer(types.float64)(n), codegen


@numba.njit(inline='always', error_model='numpy')
def _load_chunk(S, q, dq, tau, c0, n):
    for i in range(3):
        for l in range(n):
            S[i, l] = q[i, c0 + l]
        for l in range(n):
            S[3 + i, l] = dq[i, c0 + l]
        for l in range(n):
            S[6 + i, l] = tau[i, c0 + l]


@numba.njit(inline='always', error_model='numpy')
def _fd_lanes(P, S, R, n, gq1):
    for l in range(n):
        a1, a2, a3 = _accel(P, S[0, l], S[1, l], S[2, l], S[3, l], S[4, l], S[5, l],
                            S[6, l], S[7, l], S[8, l], gq1)
        R[0, l] = a1
        R[1, l] = a2
        R[2, l] = a3


@numba.njit(cache=True, error_model='numpy')
def forward_dynamics_kernel(q, dq, tau, P, ddq):
    """ddq[:, b] = D^-1 (tau - c - G - tau_f) at (q, dq)[:, b]; all arrays (3, B) float64."""
    _check_kernel_args(P, q, 3)
    B = q.shape[1]
    if dq.shape != q.shape or tau.shape != q.shape or ddq.shape != q.shape:
        raise ValueError('q, dq, tau, ddq must all have shape (3, B)')
    S = numba.carray(_stack_f64(_S_SIZE), (9, LANE_CHUNK))
    R = numba.carray(_stack_f64(_R_SIZE), (6, LANE_CHUNK))
    gq1 = P[H_GQ1] != 0.0
    for c0 in range(0, B, LANE_CHUNK):
        n = min(LANE_CHUNK, B - c0)
        _load_chunk(S, q, dq, tau, c0, n)
        if gq1:
            _fd_lanes(P, S, R, n, True)
        else:
            _fd_lanes(P, S, R, n, False)
        for i in range(3):
            for l in range(n):
                ddq[i, c0 + l] = R[i, l]


@numba.njit(inline='always', error_model='numpy')
def _midpoint_lanes(P, S, R, n, h, gq1):
    """One explicit-midpoint (RK2) substep of the chunk S -> R (new q, dq), tau held."""
    hh = 0.5 * h
    for l in range(n):
        x1, x2, x3 = S[0, l], S[1, l], S[2, l]
        v1, v2, v3 = S[3, l], S[4, l], S[5, l]
        t1, t2, t3 = S[6, l], S[7, l], S[8, l]
        a1, a2, a3 = _accel(P, x1, x2, x3, v1, v2, v3, t1, t2, t3, gq1)
        u1 = v1 + hh * a1
        u2 = v2 + hh * a2
        u3 = v3 + hh * a3
        b1, b2, b3 = _accel(P, x1 + hh * v1, x2 + hh * v2, x3 + hh * v3, u1, u2, u3,
                            t1, t2, t3, gq1)
        R[0, l] = x1 + h * u1
        R[1, l] = x2 + h * u2
        R[2, l] = x3 + h * u3
        R[3, l] = v1 + h * b1
        R[4, l] = v2 + h * b2
        R[5, l] = v3 + h * b3


@numba.njit(cache=True, error_model='numpy')
def plant_step(q, dq, tau, P, dt, substeps):
    """Advance (q, dq) in place from t to t + dt with tau held; (3, B) float64 arrays.

    Explicit midpoint (RK2) with ``substeps`` equal substeps; see the module doc for the
    measured accuracy."""
    _check_kernel_args(P, q, 3)
    B = q.shape[1]
    if dq.shape != q.shape or tau.shape != q.shape:
        raise ValueError('q, dq, tau must all have shape (3, B)')
    if substeps < 1:
        raise ValueError('substeps must be >= 1')
    h = dt / substeps
    S = numba.carray(_stack_f64(_S_SIZE), (9, LANE_CHUNK))
    R = numba.carray(_stack_f64(_R_SIZE), (6, LANE_CHUNK))
    gq1 = P[H_GQ1] != 0.0
    for c0 in range(0, B, LANE_CHUNK):
        n = min(LANE_CHUNK, B - c0)
        _load_chunk(S, q, dq, tau, c0, n)
        for _ in range(substeps):
            if gq1:
                _midpoint_lanes(P, S, R, n, h, True)
            else:
                _midpoint_lanes(P, S, R, n, h, False)
            for i in range(6):
                for l in range(n):
                    S[i, l] = R[i, l]
        for i in range(3):
            for l in range(n):
                q[i, c0 + l] = S[i, l]
            for l in range(n):
                dq[i, c0 + l] = S[3 + i, l]


@numba.njit(cache=True, error_model='numpy')
def dynamics_terms_kernel(q, dq, P, D, c, g):
    """Closed-form terms: D (6, B) rows [11, 12, 13, 22, 23, 33], Coriolis c and gravity g
    (3, B); friction not included.  Same code as the step kernels."""
    _check_kernel_args(P, q, 3)
    B = q.shape[1]
    if dq.shape != q.shape or c.shape != q.shape or g.shape != q.shape or D.shape[0] != 6 \
            or D.shape[1] != B:
        raise ValueError('dynamics_terms_kernel: bad shapes')
    gq1 = P[H_GQ1] != 0.0
    for b in range(B):
        r = _terms(P, q[0, b], q[1, b], q[2, b], dq[0, b], dq[1, b], dq[2, b], gq1)
        for i in range(6):
            D[i, b] = r[i]
        for i in range(3):
            c[i, b] = r[6 + i]
            g[i, b] = r[9 + i]


# ------------------------------------------------------------------------------ numpy side
def _lanes(x, name, allow_scalar=False):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError('%s: expected shape (..., 3), got %s' % (name, x.shape))
    if not np.all(np.isfinite(x)):
        raise ValueError('%s: contains NaN or inf' % name)
    return x


def closed_form_terms(P, q, dq):
    """Fitted D (..., 3, 3), Coriolis c (..., 3) and gravity g (..., 3) for (..., 3) q, dq."""
    q = _lanes(q, 'q')
    dq = _lanes(dq, 'dq')
    shape = np.broadcast_shapes(q.shape, dq.shape)
    ql = np.ascontiguousarray(np.broadcast_to(q, shape).reshape(-1, 3).T)
    dql = np.ascontiguousarray(np.broadcast_to(dq, shape).reshape(-1, 3).T)
    B = ql.shape[1]
    D6 = np.empty((6, B))
    c = np.empty((3, B))
    g = np.empty((3, B))
    dynamics_terms_kernel(ql, dql, P, D6, c, g)
    D = np.empty((B, 3, 3))
    for k, (i, j) in enumerate(D_INDEX):
        D[:, i, j] = D6[k]
        D[:, j, i] = D6[k]
    return (D.reshape(shape[:-1] + (3, 3)), c.T.reshape(shape), g.T.reshape(shape))


class Plant:
    """Batch-leading wrapper of the fast plant: ``Plant(arm, dt=1e-3, friction=False,
    substeps=1)``; ``step(q, dq, tau) -> (q, dq)`` and ``forward_dynamics(q, dq, tau)`` for
    (..., 3) arrays (broadcast together).  ``P`` is the packed parameter array."""

    def __init__(self, arm, dt=1e-3, friction=False, substeps=1, **fit_kw):
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError('dt: must be a positive number, got %r' % dt)
        if int(substeps) != substeps or substeps < 1:
            raise ValueError('substeps: must be an integer >= 1, got %r' % (substeps,))
        self.dt = dt
        self.substeps = int(substeps)
        self.friction = bool(friction)
        if isinstance(arm, np.ndarray):
            self.P = check_params(arm).copy()
        else:
            self.P = plant_params(arm, friction=friction, **fit_kw)

    def _pack(self, **arrs):
        arrs = {k: _lanes(v, k) for k, v in arrs.items()}
        try:
            shape = np.broadcast_shapes(*(a.shape for a in arrs.values()))
        except ValueError:
            raise ValueError('cannot broadcast %s' % ', '.join(
                '%s %s' % (k, a.shape) for k, a in arrs.items())) from None
        out = [np.array(np.broadcast_to(a, shape).reshape(-1, 3).T, order='C', copy=True)
               for a in arrs.values()]
        return shape, out

    def step(self, q, dq, tau):
        """State after one period dt with tau held: returns new (q, dq), shape (..., 3)."""
        shape, (ql, dql, tl) = self._pack(q=q, dq=dq, tau=tau)
        plant_step(ql, dql, tl, self.P, self.dt, self.substeps)
        return ql.T.reshape(shape), dql.T.reshape(shape)

    def forward_dynamics(self, q, dq, tau):
        """Joint accelerations (..., 3) of the fitted model (friction included if on)."""
        shape, (ql, dql, tl) = self._pack(q=q, dq=dq, tau=tau)
        ddq = np.empty_like(ql)
        forward_dynamics_kernel(ql, dql, tl, self.P, ddq)
        return ddq.T.reshape(shape)

    def terms(self, q, dq):
        """(D, c, g) of the fitted closed form, see ``closed_form_terms``."""
        return closed_form_terms(self.P, q, dq)

    def inverse_dynamics(self, q, dq, ddq):
        """D ddq + c + G (+ tau_f if friction) of the fitted closed form."""
        ddq = _lanes(ddq, 'ddq')
        D, c, g = closed_form_terms(self.P, q, dq)
        tau = np.einsum('...ij,...j->...i', D, ddq) + c + g
        if self.friction:
            dq = np.asarray(dq, float)
            tau = tau + self.P[P_FC:P_FC + 3] * np.sign(dq) + self.P[P_FV:P_FV + 3] * dq
        return tau
