"""``FractionalOperator``: batched discrete realisation of s^alpha (any finite real alpha).

``alpha = m + f`` (``m = floor(alpha)``, ``f`` in [0, 1)).  One sample ``x[n]`` goes through

1. the exact integer part, ``|m|`` times, first:
   * derivative (m > 0): backward difference ``D[n] = (x[n] - x[n-1]) / dt``;
   * integrator (m < 0): rectangular accumulation ``I[n] = I[n-1] + x[n] dt`` (the current
     sample is included, z-domain ``dt / (1 - z^-1)``);
   both with zero initial conditions (``x[-1] = 0``, ``I[-1] = 0``), the discrete counterpart of
   the Laplace rule ``L{D^alpha f} = s^alpha F(s)`` under zero initial conditions (Eq. 11);
2. the Oustaloup approximation of ``s^f`` (Eqs. 12-14, gain ``wh^f``), discretised section by
   section with Tustin and run as a transposed-direct-form-II cascade (see
   :mod:`fo_controllers.oustaloup`); skipped when ``f == 0``;
3. the gain ``wh^f prod b0_k``.

These are the same conventions (and the same arithmetic) the control laws of
:mod:`fo_controllers.laws` use: integral channel = rectangular integrators then ``s^f``.
"""
from __future__ import annotations

import numpy as np

from .oustaloup import (cascade_response, cascade_step, check_band, fractional_sections,
                        oustaloup_zpk, split_order)

__all__ = ['FractionalOperator']


class FractionalOperator:
    """Discrete ``s^alpha`` with sample period ``dt``, Oustaloup order ``N``, band ``[wb, wh]``.

    ``step(x)`` advances one sample; ``x`` is a scalar or an array of shape ``(B, ...)`` (any
    shape; every element is an independent lane).  The state is created on the first call with
    that shape (or after :meth:`reset`); a later call with another shape raises ``ValueError``.
    The result has the shape of ``x`` (a Python float for a scalar input).
    """

    def __init__(self, alpha, dt, N=5, wb=1e-2, wh=1e2):
        self.m, self.f = split_order(alpha)
        self.alpha = float(alpha)
        self.N, self.wb, self.wh, self.dt = check_band(N, wb, wh, dt)
        self._zpk = oustaloup_zpk(self.alpha, self.N, self.wb, self.wh)
        if self.f > 0.0:
            self.gain, self.d, self.a = fractional_sections(self.f, self.dt, self.N, self.wb,
                                                            self.wh)
        else:
            self.gain, self.d, self.a = 1.0, np.zeros(0), np.zeros(0)
        self.n_sections = int(self.d.shape[0])
        self._shape = None
        self._int = None   # (|m|, *shape): integrator sums or previous inputs of the differences
        self._sec = None   # (n_sections, *shape): cascade states

    # ------------------------------------------------------------------ properties
    @property
    def zpk(self):
        """Analog ``(zeros, poles, gain)`` of the approximation (scipy convention)."""
        z, p, k = self._zpk
        return z.copy(), p.copy(), k

    @property
    def shape(self):
        """Shape of the lanes the state was created for (None before the first step)."""
        return self._shape

    # ------------------------------------------------------------------ stepping
    def reset(self):
        """Forget the state (zero initial conditions); the next step may use any shape."""
        self._shape = None
        self._int = None
        self._sec = None

    def _alloc(self, shape):
        self._shape = shape
        self._int = np.zeros((abs(self.m),) + shape)
        self._sec = np.zeros((self.n_sections,) + shape)

    def step(self, x):
        """One sample: returns ``y[n]`` for input ``x[n]`` (scalar or array ``(B, ...)``)."""
        scalar = np.ndim(x) == 0
        xa = np.asarray(x, dtype=np.float64)
        if self._shape is None:
            self._alloc(xa.shape)
        elif xa.shape != self._shape:
            raise ValueError(f'FractionalOperator.step: input shape {xa.shape} differs from the '
                             f'state shape {self._shape}; call reset() to change it')
        y = xa.copy()
        dt = self.dt
        if self.m > 0:                       # backward differences, exact s^m
            for i in range(self.m):
                prev = self._int[i].copy()
                self._int[i] = y
                y = (y - prev) / dt
        elif self.m < 0:                     # rectangular integrators, exact s^m
            for i in range(-self.m):
                self._int[i] = self._int[i] + y * dt
                y = self._int[i].copy()
        if self.n_sections:
            y = cascade_step(y, self._sec, self.d, self.a)
            y = self.gain * y
        if scalar:
            return float(y)
        return y

    def run(self, x):
        """Filter a whole sequence ``x`` of shape ``(T, ...)`` from the current state; ``(T, ...)``."""
        x = np.asarray(x, dtype=np.float64)
        out = np.empty_like(x)
        for n in range(x.shape[0]):
            out[n] = self.step(x[n])
        return out

    # ------------------------------------------------------------------ analysis
    def frequency_response(self, w):
        """Complex response of the *discrete* filter at ``z = exp(j w dt)``, ``w`` in rad/s.

        ``H(z) = [(1 - z^-1)/dt]^m * gain * prod (1 + d_k z^-1)/(1 + a_k z^-1)`` (for m < 0 the
        first factor is the rectangular integrator ``dt/(1 - z^-1)`` to the power ``|m|``).
        """
        w = np.asarray(w, dtype=np.float64)
        zi = np.exp(-1j * w * self.dt)
        h = cascade_response(w, self.dt, self.d, self.a, self.gain)
        if self.m != 0:
            h = h * ((1.0 - zi) / self.dt) ** self.m
        return h

    def __repr__(self):
        return (f'FractionalOperator(alpha={self.alpha!r}, dt={self.dt!r}, N={self.N}, '
                f'wb={self.wb!r}, wh={self.wh!r})')
