"""External joint-torque disturbance of the paper's robustness test (section 5.3).

Paper Eq. 31: tau_d(t) = 0 for t < 2 s, else (250, 350, 450) sin(t) + (250, 350, 450) N m.

Note that the sine runs on absolute time t (not t - t_start), as printed: at t = 2 s the torque
steps from 0 to A_i (sin 2 + 1), about 1.909 A_i.  The disturbance is added to the control torque
(episode semantics in docs/ARCHITECTURE.md: ``tau = u + d[k]`` at ``t_k``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['disturbance_torque', 'Disturbance', 'EQ31_AMPLITUDE', 'EQ31_OFFSET', 'EQ31_T_START',
           'EQ31_OMEGA']

EQ31_AMPLITUDE = (250.0, 350.0, 450.0)   # N m, joints 1, 2, 3
EQ31_OFFSET = (250.0, 350.0, 450.0)      # N m
EQ31_T_START = 2.0                       # s
EQ31_OMEGA = 1.0                         # rad/s


def disturbance_torque(t, amplitude=EQ31_AMPLITUDE, offset=EQ31_OFFSET, t_start=EQ31_T_START,
                       omega=EQ31_OMEGA):
    """Disturbance torque at time(s) ``t`` (any shape ``(...)``) -> ``(..., 3)`` N m."""
    # Eq. 31: tau_d = 0 for t < t_start, amplitude * sin(omega t) + offset for t >= t_start
    t = np.asarray(t, dtype=float)
    amp = np.asarray(amplitude, dtype=float)
    off = np.asarray(offset, dtype=float)
    tt = t[..., None]
    return np.where(tt >= t_start, amp * np.sin(omega * tt) + off, 0.0)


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
