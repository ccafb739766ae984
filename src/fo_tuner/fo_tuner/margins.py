"""Stability margins of a tuned controller: time-domain delay margin and per-joint frequency-domain
margins (gain, phase, crossover, delay) computed with python-control (issue #10, point 2).

API (every function returns plain-Python / JSON-able values)
-------------------------------------------------------------
``time_delay_margin(ctype, params, spec=None, d_max=20, ratio=2.0) -> dict``
    The largest d <= d_max (samples of ``spec.dt``) such that every episode with an actuation
    delay of 0..d samples (``EpisodeSpec.delay``: u_k applied at step k + d) stays alive and has
    ITAE <= ratio x ITAE(d = 0). All 21 delays run in one engine call
    (``episode.evaluate_scenarios``). Keys: ``delay_margin`` (int samples; -1 if d = 0 itself
    diverges), ``delay_margin_ms``, ``itae`` (list, d = 0..d_max), ``diverged`` (list of bool),
    ``d_max``, ``ratio``.
``frequency_margins(ctype, params, spec=None, arm=None, n_points=12, delay=0, loops=True,
ratio=2.0) -> dict``
    The loop linearised at ``n_points`` points of the path (equally spaced in time along
    ``spec.trajectory``), worst over the points. Keys:

    * ``delay_margin_samples``: the 3-joint loop with every joint delayed by d samples (as in
      the episode), the largest d with the frozen closed loop stable at every point (spectral
      radius < 1), -1 if unstable at d = 0; ``delay_margin_samples_points`` (per point);
    * ``delay_margin_samples_horizon``: the same with the finite-horizon criterion (a frozen
      point is unstable only where its fastest mode grows by more than ``ratio`` over the
      samples the path spends there, ``dwell_samples`` = N / n_points), the one compared with
      the time-domain margin; ``..._horizon_points``; ``spectral_radius`` (per point, per d);
    * ``joints`` (``loops=True``; list of 3 dicts, loop at a time: joint j's loop broken, the
      other two closed, no delay): ``gain_margin`` (ratio; the smallest upward one; < 1 means
      only a downward margin exists below Nyquist, as for the PID loops with their integrator;
      inf if the phase never crosses -180 deg), ``gain_margin_db``, ``phase_margin_deg`` (worst
      over the points), ``crossover_rad_s``, ``phase_crossover_rad_s``, ``delay_margin_ms``
      (min over the crossovers of PM_i / wc_i, at the worst point), ``delay_margin_samples``
      (largest integer d with d dt < that), ``stable``, ``worst_point``, ``D_jj`` (per point);
    * ``loop_delay_margin_samples`` / ``_ms`` (min over joints), ``stable``, ``points_t`` (s),
      ``delay``, ``model`` (text).
``margins(ctype, params, spec=None, arm=None, n_points=12, d_max=20, ratio=2.0, loops=True)``
    Both: ``{'time': time_delay_margin(...), 'frequency': frequency_margins(...),
    'agree': |d_time - min(d_freq_horizon, d_max)| <= 1}`` (what ``results.json`` / the report
    carry). Cost (2-core host under load): ~0.5 s with ``loops=False``, ~5-10 s with the
    per-joint loops (3000-point frequency responses, 12 points x 3 joints).

Lower-level pieces: ``controller_matrices`` / ``controller_ss`` (the law's exact discrete state
space per joint), ``arm_linearization`` and ``arm_plant_ss`` (the ZOH 3-joint plant),
``joint_plant_ss`` and ``loop_ss`` (a decoupled SISO joint loop with z^-d, for textbook
checks), ``loop_margins`` (margins of one SISO discrete loop), ``siso_response``.

Model (design choices, README "Margins and Monte Carlo")
--------------------------------------------------------
* Controller: the per-joint law exactly as the kernel runs it. Its discrete state space
  (x_{k+1} = A x_k + B [e_k, de_k], u_k = C x_k + D [e_k, de_k]) is read off
  ``fo_controllers.laws.control_step`` itself by probing it with unit states and unit inputs
  (the law is linear; every Oustaloup/Tustin section, the rectangular integrators, the tilt and
  the derivative channel on ``de = dq_ref - dq`` are in it, bit for bit as in the episode), then
  pruned of the states that are structurally unobservable or unreachable (exact zeros: scratch
  rows, an unused second integrator). A test replays random inputs through the state space and
  the kernel.
* Plant: the full linearisation of the 3-joint dynamics about the reference (q*, dq*, ddq*)
  and the torque producing it (gravity stiffness, Coriolis, inertial coupling, viscous friction
  when ``spec.friction``; central differences of ``Arm.forward_dynamics``), discretised by
  zero-order hold at dt with outputs (q, dq): the episode samples q and dq at step k, computes
  u_k and holds it over the step. ``full=False``: inertia and Fv only.
* Loop: L(z) = K(z) P(z) z^-d with e = -q, de = -dq (negative unit feedback). Per-joint margins
  from the exact frequency response of the loop-at-a-time L_j on a dense grid up to Nyquist
  (complex Schur form, one triangular solve per frequency), by ``control.stability_margins`` on
  that frequency-response data. Delay margins of the 3-joint loop from the eigenvalues of the
  closed loop with the delay line appended (one OpenBLAS thread: threaded LAPACK on a loaded
  2-core host was 70x slower).
* Frozen-point analysis is conservative for a time-varying loop: the tuned FOPID is frozen-
  unstable at d = 1 at 2 of 12 points (spectral radius 1.0006, e-folding in 1.6 s) and survives
  d = 2 in the episode; hence the finite-horizon criterion for the comparison.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['controller_matrices', 'controller_ss', 'joint_plant_ss', 'arm_plant_ss',
           'arm_linearization', 'siso_response', 'loop_ss',
           'loop_margins', 'frequency_margins', 'time_delay_margin', 'margins', 'path_points']


def _control():
    try:
        import control
    except ImportError as exc:     # pragma: no cover - a declared dependency
        raise ImportError('fo_tuner.margins needs python-control (pip install control)') from exc
    return control


# ----------------------------------------------------------------------------- BLAS threads
_SET = ('scipy_openblas_set_num_threads64_', 'scipy_openblas_set_num_threads',
        'openblas_set_num_threads64_', 'openblas_set_num_threads')


class _one_blas_thread:
    """Run the small dense linear algebra here on one OpenBLAS thread: with threads, a 113 x 113
    eigenvalue problem on a loaded 2-core machine took 0.8 s instead of 0.01 s (measured).
    Best effort (no-op where the library cannot be found); restores the count on exit."""

    def __enter__(self):
        import ctypes
        self._saved = []
        try:
            libs = {ln.split()[-1] for ln in open('/proc/self/maps') if 'openblas' in ln.lower()}
        except OSError:
            libs = set()
        for path in libs:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for name in _SET:
                f = getattr(lib, name, None)
                g = getattr(lib, name.replace('set_', 'get_'), None)
                if f is not None and g is not None:
                    self._saved.append((f, int(g())))
                    f(1)
                    break
        return self

    def __exit__(self, *exc):
        for f, n in self._saved:
            f(n)
        return False


# ----------------------------------------------------------------------------- controller
def _prune(A, B, C):
    """Indices of the states that are structurally reachable from the inputs and observable
    at the output (exact-zero pattern)."""
    n = A.shape[0]
    nz = A != 0.0
    obs = C.reshape(-1) != 0.0
    while True:                     # observable: feeds the output or an observable state
        new = obs | (nz[obs].any(axis=0) if obs.any() else np.zeros(n, bool))
        if (new == obs).all():
            break
        obs = new
    rea = (B != 0.0).any(axis=1)
    while True:                     # reachable: fed by an input or a reachable state
        new = rea | (nz[:, rea].any(axis=1) if rea.any() else np.zeros(n, bool))
        if (new == rea).all():
            break
        rea = new
    return np.flatnonzero(obs & rea)


def controller_matrices(ctype, params, dt=1e-3, N=5, wb=1e-2, wh=1e2):
    """Per joint (A, B, C, D) of the discrete law, inputs (e, de), output u (see module doc).

    ``params``: one parameter set, (3*P,) or (3, P). Returns a list of 3 tuples of numpy arrays
    (already pruned)."""
    from fo_controllers.laws import ControlLaw, control_step
    law = ControlLaw(ctype, np.asarray(params, dtype=np.float64).reshape(1, -1), dt=dt, N=N,
                     wb=wb, wh=wh)
    coef = law.coef
    if coef.shape[2] != 1:
        raise ValueError('controller_matrices: one parameter set expected, got %d'
                         % coef.shape[2])
    NS = law.state.shape[1]
    M = NS + 2
    coef_p = np.ascontiguousarray(np.repeat(coef, M, axis=2))
    state = np.zeros((3, NS, M))
    for b in range(NS):
        state[:, b, b] = 1.0
    e = np.zeros((3, M))
    de = np.zeros((3, M))
    e[:, NS] = 1.0
    de[:, NS + 1] = 1.0
    u = np.zeros((3, M))
    control_step(e, de, coef_p, state, u)
    out = []
    for j in range(3):
        A, B = state[j, :, :NS].copy(), state[j, :, NS:].copy()
        C, D = u[j, :NS].reshape(1, NS).copy(), u[j, NS:].reshape(1, 2).copy()
        keep = _prune(A, B, C)
        out.append((A[np.ix_(keep, keep)], B[keep], C[:, keep], D))
    return out


def controller_ss(ctype, params, dt=1e-3, N=5, wb=1e-2, wh=1e2):
    """The per-joint laws as python-control discrete ``StateSpace`` (inputs e, de; output u)."""
    ct = _control()
    return [ct.ss(A, B, C, D, dt) for A, B, C, D in
            controller_matrices(ctype, params, dt, N, wb, wh)]


# ----------------------------------------------------------------------------- plant, loop
def joint_plant_ss(D_jj, Fv_j=0.0, dt=1e-3):
    """ZOH discretisation of D_jj ddq + Fv_j dq = tau: input tau, outputs (q, dq)."""
    ct = _control()
    D_jj, Fv_j = float(D_jj), float(Fv_j)
    if not (D_jj > 0 and math.isfinite(D_jj)) or not (Fv_j >= 0 and math.isfinite(Fv_j)):
        raise ValueError('joint_plant_ss: need D_jj > 0 and Fv_j >= 0, got %r, %r'
                         % (D_jj, Fv_j))
    Pc = ct.ss([[0.0, 1.0], [0.0, -Fv_j / D_jj]], [[0.0], [1.0 / D_jj]], np.eye(2),
               np.zeros((2, 1)))
    return ct.c2d(Pc, dt, method='zoh')


def _delay_ss(d, dt):
    ct = _control()
    if d == 0:
        return ct.ss([], [], [], [[1.0]], dt)
    A = np.eye(d, k=-1)
    B = np.zeros((d, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, d))
    C[0, -1] = 1.0
    return ct.ss(A, B, C, [[0.0]], dt)


def loop_ss(ctrl, plant, delay=0):
    """Loop transfer L(z) = C(z) P(z) z^-delay for negative unit feedback: the controller sees
    (e, de) = -(q, dq). ``ctrl``: 2-input StateSpace; ``plant``: 2-output StateSpace."""
    d = int(delay)
    if d < 0:
        raise ValueError('loop_ss: delay must be >= 0')
    return ctrl * plant * _delay_ss(d, plant.dt)


def _cl_matrix(A, B, C, d):
    """Closed-loop state matrix of the strictly proper loop (A, B, C) (m inputs = m outputs) in
    negative unit feedback with a d-sample delay on every channel: u_k = -y_{k-d}."""
    n, m = A.shape[0], B.shape[1]
    if d == 0:
        return A - B @ C
    N = n + m * d
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, n + m * (d - 1):] = B                  # applied command: the oldest in the line
    M[n:n + m, :n] = -C                          # newest command
    for i in range(1, d):
        M[n + m * i:n + m * (i + 1), n + m * (i - 1):n + m * i] = np.eye(m)
    return M


def _rho(M):
    return float(np.abs(np.linalg.eigvals(M)).max()) if M.size else 0.0


def _matrices(L):
    A, B, C, D = (np.asarray(x, dtype=float) for x in (L.A, L.B, L.C, L.D))
    if np.any(D != 0.0):
        raise ValueError('margins: the loop must be strictly proper (ZOH plant)')
    return A, B, C


def _eig_delay_margin(L, d_cap=50, steps=None, ratio=2.0):
    """Largest integer d with the closed loop of L (SISO or square MIMO, every channel delayed
    by d' samples) stable for all d' <= d (spectral radius < 1); -1: unstable at d = 0.
    With ``steps``, also the finite-horizon margin: the largest d with rho(d')^steps <= ratio
    for all d' <= d (a mode that grows by less than ``ratio`` over ``steps`` samples is
    tolerated). Returns the strict margin, or (strict, finite-horizon, [rho(d)])."""
    A, B, C = _matrices(L)
    strict = horizon = -1
    rhos = []
    for d in range(int(d_cap) + 1):
        r = _rho(_cl_matrix(A, B, C, d))
        rhos.append(r)
        ok_s = r < 1.0 - 1e-12 and strict == d - 1
        ok_h = steps is not None and horizon == d - 1 and (
            r < 1.0 - 1e-12 or steps * math.log(r) <= math.log(ratio))
        strict = d if ok_s else strict
        horizon = d if ok_h else horizon
        if not ok_s and not ok_h:
            break
    return strict if steps is None else (strict, horizon, rhos)


def loop_margins(L, n_grid=3000, w_min=1e-2, eig=True, d_cap=100):
    """Margins of a SISO strictly proper discrete loop L (StateSpace, L.dt > 0), negative unit
    feedback: dict with gain_margin, gain_margin_db, phase_margin_deg, crossover_rad_s,
    phase_crossover_rad_s, delay_margin_ms, delay_margin_samples (from PM / wc),
    delay_margin_samples_eig (closed-loop eigenvalues with z^-d, when ``eig``), stable."""
    ct = _control()
    dt = float(L.dt)
    w = np.logspace(math.log10(w_min), math.log10(math.pi / dt * (1 - 1e-9)), int(n_grid))
    mats = _matrices(L)
    with _one_blas_thread():
        resp = siso_response(*mats, np.exp(1j * w * dt))
        return _margins_from_response(ct, resp, w, dt, L if eig else None, mats, d_cap)


def siso_response(A, B, C, z):
    """C (z I - A)^-1 B at the points z (SISO): complex Schur form of A once, then one
    triangular solve per point (python-control's general evaluation is O(n^3) per point)."""
    from scipy.linalg import schur, solve_triangular
    A = np.asarray(A, dtype=float)
    if A.shape[0] == 0:
        return np.zeros(len(z), complex)
    T, U = schur(A.astype(complex), output='complex')
    b = U.conj().T @ np.asarray(B, dtype=float).reshape(-1)
    c = np.asarray(C, dtype=float).reshape(-1) @ U
    n = A.shape[0]
    out = np.empty(len(z), complex)
    eye = np.eye(n)
    for i, zi in enumerate(z):
        out[i] = c @ solve_triangular(zi * eye - T, b, check_finite=False)
    return out


def _margins_from_response(ct, resp, w, dt, L_eig, mats, d_cap=100):
    fr = ct.frd(resp, w, smooth=True)
    gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(fr, returnall=True)
    gm, pm, wpc, wgc = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (gm, pm, wpc, wgc))
    A, B, C = mats
    stable = _rho(_cl_matrix(A, B, C, 0)) < 1.0 - 1e-12
    # delay margin over every gain crossover: the extra phase lag that brings L to -1 there
    dm = math.inf
    pm_min, wc_min = math.inf, math.nan
    for p_i, w_i in zip(pm, wgc):
        if not (math.isfinite(p_i) and math.isfinite(w_i) and w_i > 0):
            continue
        if p_i < pm_min:
            pm_min, wc_min = float(p_i), float(w_i)
        dm = min(dm, (math.radians(p_i) % (2 * math.pi)) / w_i)
    g = [float(x) for x in gm if math.isfinite(x) and x > 0]
    up = [x for x in g if x >= 1.0]          # the usual (upward) gain margin if there is one
    gmin = min(up) if up else (max(g) if g else math.inf)
    wp = float(wpc[list(gm).index(gmin)]) if g else math.nan
    if not stable:
        dm = 0.0
    if not stable:
        dms = -1
    elif math.isfinite(dm):
        dms = int(math.ceil(dm / dt - 1e-9)) - 1     # largest integer d with d dt < PM / wc
    else:
        dms = 10 ** 6
    out = {'gain_margin': gmin,
           'gain_margin_db': 20 * math.log10(gmin) if math.isfinite(gmin) else math.inf,
           'phase_margin_deg': pm_min, 'crossover_rad_s': wc_min, 'phase_crossover_rad_s': wp,
           'delay_margin_ms': float(dm * 1e3), 'delay_margin_samples': dms,
           'stable': bool(stable)}
    if L_eig is not None:
        out['delay_margin_samples_eig'] = _eig_delay_margin(L_eig, d_cap)
    return out


def path_points(spec=None, n_points=5, full=False):
    """(t (n,), q_ref (n, 3)) at n points equally spaced in time along spec's trajectory;
    ``full``: also dq_ref and ddq_ref (central differences of dq_ref)."""
    from .episode import EpisodeSpec, episode_data
    spec = spec or EpisodeSpec()
    data = episode_data(spec)
    N = data.n_steps
    n_points = max(int(n_points), 1)
    idx = np.linspace(0, N - 1, n_points + 1)[:-1].round().astype(int)
    if not full:
        return data.t[idx].copy(), data.qref[idx].copy()
    ddq = np.gradient(data.dqref, spec.dt, axis=0)
    return data.t[idx].copy(), data.qref[idx].copy(), data.dqref[idx].copy(), ddq[idx].copy()


def arm_linearization(arm, q, dq, ddq, friction=False, h=1e-6):
    """Full linearisation of the 3-joint dynamics about the reference point (q, dq, ddq) with
    the torque that produces it: d/dt [dq_err; ddq_err] = A [q_err; dq_err] + B tau_err, by
    central differences of ``arm.forward_dynamics`` (gravity stiffness, Coriolis, inertial
    coupling, viscous friction; Coulomb friction has no slope away from dq = 0).
    Returns (A (6, 6), B (6, 3))."""
    q, dq, ddq = (np.asarray(v, dtype=float) for v in (q, dq, ddq))
    tau = arm.inverse_dynamics(q, dq, ddq, friction=friction)
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    E = np.eye(3) * h
    fq = [(arm.forward_dynamics(q + E[i], dq, tau, friction=friction)
           - arm.forward_dynamics(q - E[i], dq, tau, friction=friction)) / (2 * h)
          for i in range(3)]
    fv = [(arm.forward_dynamics(q, dq + E[i], tau, friction=friction)
           - arm.forward_dynamics(q, dq - E[i], tau, friction=friction)) / (2 * h)
          for i in range(3)]
    A[3:, :3] = np.stack(fq, axis=1)
    A[3:, 3:] = np.stack(fv, axis=1)
    B = np.zeros((6, 3))
    B[3:] = np.linalg.inv(arm.mass_matrix(q))
    return A, B


def arm_plant_ss(D, Fv=(0.0, 0.0, 0.0), dt=1e-3, AB=None):
    """ZOH discretisation of a 3-joint linear plant, input tau (3), outputs
    (q1, dq1, q2, dq2, q3, dq3): ``AB = (A, B)`` from :func:`arm_linearization`, or else the
    inertial part only, D ddq + diag(Fv) dq = tau (``D`` (3, 3))."""
    ct = _control()
    if AB is not None:
        A, B = (np.asarray(x, dtype=float) for x in AB)
    else:
        D = np.asarray(D, dtype=float)
        Di = np.linalg.inv(D)
        Fv = np.asarray(Fv, dtype=float)
        A = np.zeros((6, 6))
        A[:3, 3:] = np.eye(3)
        A[3:, 3:] = -Di * Fv[None, :]
        B = np.zeros((6, 3))
        B[3:] = Di
    C = np.zeros((6, 6))
    for j in range(3):
        C[2 * j, j] = 1.0
        C[2 * j + 1, 3 + j] = 1.0
    return ct.c2d(ct.ss(A, B, C, np.zeros((6, 3))), dt, method='zoh')


def _loop_at_a_time(L, j):
    """SISO loop of channel j with the other channels closed (negative unit feedback)."""
    ct = _control()
    A, B, C = _matrices(L)
    S = np.ones(B.shape[1])
    S[j] = 0.0
    Aj = A - B @ (S[:, None] * C)
    return ct.ss(Aj, B[:, j:j + 1], C[j:j + 1], [[0.0]], L.dt)


def frequency_margins(ctype, params, spec=None, arm=None, n_points=12, delay=0, eig=True,
                      d_cap=21, full=True, loops=True, ratio=2.0):
    """Margins at ``n_points`` path points, worst over the points (module doc). ``full``: the
    full linearisation (:func:`arm_linearization`); False: inertia (and Fv) only. ``loops``:
    the per-joint loop-at-a-time margins (the costly part); ``eig``: the delay margins of the
    3-joint loop by eigenvalues."""
    with _one_blas_thread():
        return _frequency_margins(ctype, params, spec, arm, n_points, delay, eig, d_cap, full,
                                  loops, ratio)


def _frequency_margins(ctype, params, spec, arm, n_points, delay, eig, d_cap, full, loops,
                       ratio):
    from fo_robot_sim.model import Arm
    from .episode import EpisodeSpec
    ct = _control()
    spec = spec or EpisodeSpec()
    arm = arm or Arm.rx60()
    ts, qs, dqs, ddqs = path_points(spec, n_points, full=True)
    from .episode import episode_data
    path_t = episode_data(spec).t
    Dm = arm.mass_matrix(qs)                                   # (n, 3, 3)
    ctrls = controller_ss(ctype, params, spec.dt, spec.oustaloup_N, spec.wb, spec.wh)
    K = ct.append(*ctrls)                  # inputs (e1, de1, e2, de2, e3, de3), outputs u1..u3
    Fv = np.asarray(arm.Fv) if spec.friction else np.zeros(3)
    dly = ct.append(*[_delay_ss(int(delay), spec.dt)] * 3)
    per = [[None] * len(ts) for _ in range(3)]
    mimo, mimo_h, rhos = [], [], []
    dwell = max(int(round(len(path_t) / len(ts))), 1)     # samples the path spends per point
    for p in range(len(ts)):
        if full:
            AB = arm_linearization(arm, qs[p], dqs[p], ddqs[p], bool(spec.friction))
        else:
            AB = None
        L = K * arm_plant_ss(Dm[p], Fv, spec.dt, AB) * dly     # 3x3 loop u -> u'
        if eig:
            m_s, m_h, r = _eig_delay_margin(L, d_cap, steps=dwell, ratio=ratio)
            mimo.append(m_s)
            mimo_h.append(m_h)
            rhos.append(r)
        if loops:
            for j in range(3):
                per[j][p] = loop_margins(_loop_at_a_time(L, j), eig=False)
    joints = []
    for j in range(3 if loops else 0):
        pj = per[j]
        worst = min(range(len(pj)), key=lambda i: (pj[i]['delay_margin_ms'],
                                                   pj[i]['phase_margin_deg']))
        rec = dict(pj[worst])
        rec['gain_margin'] = min(x['gain_margin'] for x in pj)
        rec['gain_margin_db'] = min(x['gain_margin_db'] for x in pj)
        rec['phase_margin_deg'] = min(x['phase_margin_deg'] for x in pj)
        rec['stable'] = all(x['stable'] for x in pj)
        rec['delay_margin_samples'] = min(x['delay_margin_samples'] for x in pj)
        rec['worst_point'] = int(worst)
        rec['D_jj'] = [float(Dm[p, j, j]) for p in range(len(ts))]
        joints.append(rec)
    out = {'joints': joints,
           'loop_delay_margin_samples': min((r['delay_margin_samples'] for r in joints),
                                            default=None),
           'loop_delay_margin_ms': min((r['delay_margin_ms'] for r in joints), default=None),
           'points_t': [float(x) for x in ts], 'delay': int(delay),
           'model': ('full 3-joint linearisation about the reference' if full else
                     '3-joint inertia D(q*) ddq + Fv dq = tau') +
                    ' (ZOH, dt) at %d path points, exact discrete law, z^-d; per joint: loop '
                    'at a time, others closed' % len(ts)}
    if eig:
        # every joint delayed together, closed-loop eigenvalues at each frozen point
        out['stable'] = min(mimo) >= 0
        out['delay_margin_samples'] = min(mimo)
        out['delay_margin_samples_points'] = mimo
        out['delay_margin_samples_horizon'] = min(mimo_h)
        out['delay_margin_samples_horizon_points'] = mimo_h
        out['dwell_samples'] = dwell
        out['spectral_radius'] = rhos
    return out


# ----------------------------------------------------------------------------- time domain
def time_delay_margin(ctype, params, spec=None, d_max=20, ratio=2.0):
    """Largest d <= d_max with every delay 0..d alive and ITAE <= ratio x ITAE(0) (module doc)."""
    from . import episode as ep
    spec = spec or ep.EpisodeSpec()
    d_max = int(d_max)
    if d_max < 0:
        raise ValueError('time_delay_margin: d_max must be >= 0')
    x = np.asarray(params, dtype=np.float64).reshape(1, -1)
    specs = [spec.replace(delay=d) for d in range(d_max + 1)]
    if hasattr(ep, 'evaluate_scenarios'):
        res = ep.evaluate_scenarios(specs, ctype, x)
        itae = [float(r.itae[0]) for r in res.results]
        div = [bool(r.diverged[0]) for r in res.results]
    else:                                                     # pragma: no cover
        rs = [ep.evaluate(sp, ctype, x) for sp in specs]
        itae = [float(r.itae[0]) for r in rs]
        div = [bool(r.diverged[0]) for r in rs]
    dm = -1
    if not div[0]:
        for d in range(d_max + 1):
            if div[d] or not itae[d] <= ratio * itae[0]:
                break
            dm = d
    return {'delay_margin': dm, 'delay_margin_ms': dm * spec.dt * 1e3 if dm >= 0 else None,
            'itae': itae, 'diverged': div, 'd_max': d_max, 'ratio': float(ratio)}


def margins(ctype, params, spec=None, arm=None, n_points=12, d_max=20, ratio=2.0, loops=True):
    """Time- and frequency-domain margins of one controller (module doc)."""
    td = time_delay_margin(ctype, params, spec, d_max, ratio)
    fd = frequency_margins(ctype, params, spec, arm, n_points, d_cap=d_max + 1, loops=loops,
                           ratio=ratio)
    d_f = min(fd['delay_margin_samples_horizon'], d_max)
    return {'time': td, 'frequency': fd, 'agree': abs(td['delay_margin'] - d_f) <= 1}
