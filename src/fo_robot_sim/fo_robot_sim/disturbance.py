"""External joint-torque disturbance of the paper's robustness test (section 5.3).

Paper Eq. 31: tau_d(t) = 0 for t < 2 s, else (250, 350, 450) sin(t) + (250, 350, 450) N m.

Note that the sine runs on absolute time t (not t - t_start), as printed: at t = 2 s the torque
steps from 0 to A_i (sin 2 + 1), about 1.909 A_i.  The disturbance is added to the control torque
(episode semantics in docs/ARCHITECTURE.md: ``tau = u + d[k]`` at ``t_k``).

As printed, Eq. 31 peaks at 2 A_i = 500 / 700 / 900 N m, 4x, 10x and 24x the arm's rated torques
(126 / 71 / 38 N m, :data:`RATED_TORQUE`): no controller of a real RX-60 can resist it.  The
resistible variant keeps Eq. 31's shape (A sin t + A from t = 2 s) and sets its peak 2 A_j to a
fraction of joint j's rated torque: :func:`eq31` ``(t, peak=scale * rated)``, see
:func:`peak_from_scale`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['disturbance_torque', 'Disturbance', 'EQ31_AMPLITUDE', 'EQ31_OFFSET', 'EQ31_T_START',
           'EQ31_OMEGA', 'RATED_TORQUE', 'eq31', 'eq31_amplitude', 'peak_from_scale']

EQ31_AMPLITUDE = (250.0, 350.0, 450.0)   # N m, joints 1, 2, 3
EQ31_OFFSET = (250.0, 350.0, 450.0)      # N m
EQ31_T_START = 2.0                       # s
EQ31_OMEGA = 1.0                         # rad/s
#: Rated (continuous) joint torques of the arm, N m (TX60 URDF effort limits, spec section 1);
#: ``fo_robot_sim.model.Arm.rated_torque`` when the arm exposes it.
RATED_TORQUE = (126.0, 71.0, 38.0)


def disturbance_torque(t, amplitude=EQ31_AMPLITUDE, offset=EQ31_OFFSET, t_start=EQ31_T_START,
                       omega=EQ31_OMEGA):
    """Disturbance torque at time(s) ``t`` (any shape ``(...)``) -> ``(..., 3)`` N m."""
    # Eq. 31: tau_d = 0 for t < t_start, amplitude * sin(omega t) + offset for t >= t_start
    t = np.asarray(t, dtype=float)
    amp = np.asarray(amplitude, dtype=float)
    off = np.asarray(offset, dtype=float)
    tt = t[..., None]
    return np.where(tt >= t_start, amp * np.sin(omega * tt) + off, 0.0)


def eq31_amplitude(peak=None):
    """Amplitude (= offset) A (3,) of Eq. 31 whose series peaks (sup over t of A sin t + A = 2 A)
    at ``peak`` (3,) N m; ``None``: the printed (250, 350, 450)."""
    if peak is None:
        return np.asarray(EQ31_AMPLITUDE, dtype=float)
    p = np.asarray(peak, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError(f'peak needs 3 finite values >= 0 (N m), got {peak!r}')
    return p / 2.0


def eq31(t, peak=None):
    """Eq. 31 at time(s) ``t`` -> ``(..., 3)`` N m.

    ``peak=None``: as printed (250 sin t + 250, 350 sin t + 350, 450 sin t + 450 N m for
    t >= 2 s).  ``peak`` (3,): the same shape, each joint's series scaled so that its maximum
    (2 A_j, reached at t = 5 pi / 2) equals ``peak[j]``, i.e. A_j = peak_j / 2.  The node
    (``nodes/disturbance.py``) and the episode engine both call this function (same bits)."""
    a = eq31_amplitude(peak)
    # Eq. 31 with amplitude = offset = A
    return disturbance_torque(t, a, a)


def peak_from_scale(scale, rated=None):
    """Peak torques (3,) N m of the resistible disturbance: ``scale`` x the rated torques
    (``rated`` (3,), default :data:`RATED_TORQUE`).  ``scale`` None or 0 means "as printed" to
    callers and gives None here."""
    if scale is None or float(scale) == 0.0:
        return None
    s = float(scale)
    if not np.isfinite(s) or s < 0:
        raise ValueError(f'disturbance scale must be finite and >= 0, got {scale!r}')
    r = np.asarray(RATED_TORQUE if rated is None else rated, dtype=float).reshape(-1)
    if r.shape != (3,) or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(f'rated torques need 3 finite values > 0, got {rated!r}')
    return s * r


@dataclass
class Disturbance:
    """Configurable Eq. 31 disturbance; ``enabled=False`` gives zeros of the same shape."""
    amplitude: tuple = EQ31_AMPLITUDE
    offset: tuple = EQ31_OFFSET
    t_start: float = EQ31_T_START
    omega: float = EQ31_OMEGA
    enabled: bool = True

    def sample(self, t):
        """Torque at times ``t`` ``(...)`` -> ``(..., 3)`` (zeros when disabled)."""
        if not self.enabled:
            return np.zeros(np.shape(t) + (3,))
        return disturbance_torque(t, self.amplitude, self.offset, self.t_start, self.omega)

    __call__ = sample

    @classmethod
    def off(cls) -> 'Disturbance':
        return cls(enabled=False)

    def as_dict(self) -> dict:
        return {'amplitude': list(map(float, self.amplitude)), 'offset': list(map(float, self.offset)),
                't_start': float(self.t_start), 'omega': float(self.omega),
                'enabled': bool(self.enabled)}

    @classmethod
    def from_dict(cls, d) -> 'Disturbance':
        d = dict(d or {})
        return cls(amplitude=tuple(d.get('amplitude', EQ31_AMPLITUDE)),
                   offset=tuple(d.get('offset', EQ31_OFFSET)),
                   t_start=float(d.get('t_start', EQ31_T_START)),
                   omega=float(d.get('omega', EQ31_OMEGA)),
                   enabled=bool(d.get('enabled', True)))
