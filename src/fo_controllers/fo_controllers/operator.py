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

These are the same conventions the control laws of :mod:`fo_controllers.laws` use (integral
channel = rectangular integrators then ``s^f``); the laws sum the same sections in parallel form
(:func:`~fo_controllers.oustaloup.parallel_sections`), this operator runs them as the cascade:
two realisations of one transfer function, which the tests compare.
"""
from __future__ import annotations

import numba
import numpy as np

from .oustaloup import (cascade_response, check_band, fractional_sections, oustaloup_zpk,
                        split_order)

__all__ = ['FractionalOperator']


@numba.njit(cache=True, error_model='numpy')
def _operator_run(x, ist, sst, d, a, gain, m, dt, out):
    """Run ``x`` (T, L) through the operator, lanes last; ``ist`` (|m|, L) integer-part states,
    ``sst`` (M, L) cascade states, both updated in place; ``out`` (T, L).  The branches on ``m``
    and ``M`` are the same for every lane.  Same arithmetic as
    :func:`fo_controllers.oustaloup.cascade_step` (no FMA, no fastmath).
    """
    T = x.shape[0]
    L = x.shape[1]
    M = d.shape[0]
    for n in range(T):
        for lane in range(L):
            y = x[n, lane]
            if m > 0:
                for i in range(m):                  # backward difference
                    prev = ist[i, lane]
                    ist[i, lane] = y
                    y = (y - prev) / dt
            elif m < 0:
                for i in range(-m):                 # rectangular integrator
                    acc = ist[i, lane] + y * dt
                    ist[i, lane] = acc
                    y = acc
            if M > 0:
                for k in range(M):                  # normalised TDF-II sections
                    xk = y
                    y = xk + sst[k, lane]
                    sst[k, lane] = d[k] * xk - a[k] * y
                y = gain * y
            out[n, lane] = y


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
        self._int = None   # (|m|, L): integrator sums or previous inputs of the differences
        self._sec = None   # (n_sections, L): cascade states (L = number of lanes)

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
        L = int(np.prod(shape, dtype=np.int64))
        self._int = np.zeros((abs(self.m), L))
        self._sec = np.zeros((self.n_sections, L))

    def _check(self, shape):
        if self._shape is None:
            self._alloc(shape)
        elif shape != self._shape:
            raise ValueError(f'FractionalOperator: input shape {shape} differs from the state '
                             f'shape {self._shape}; call reset() to change it')

    def step(self, x):
        """One sample: returns ``y[n]`` for input ``x[n]`` (scalar or array ``(B, ...)``)."""
        scalar = np.ndim(x) == 0
        xa = np.asarray(x, dtype=np.float64)
        self._check(xa.shape)
        x2 = np.ascontiguousarray(xa.reshape(1, -1))
        out = np.empty_like(x2)
        _operator_run(x2, self._int, self._sec, self.d, self.a, self.gain, self.m, self.dt, out)
        if scalar:
            return float(out[0, 0])
        return out.reshape(xa.shape)

    def run(self, x):
        """Filter a sequence ``x`` of shape ``(T, ...)`` from the current state; returns
        ``(T, ...)``, identical to calling :meth:`step` T times (one compiled loop)."""
        xa = np.asarray(x, dtype=np.float64)
        if xa.ndim == 0:
            raise ValueError('run: x must have a leading time axis')
        self._check(xa.shape[1:])
        x2 = np.ascontiguousarray(xa.reshape(xa.shape[0], -1))
        out = np.empty_like(x2)
        _operator_run(x2, self._int, self._sec, self.d, self.a, self.gain, self.m, self.dt, out)
        return out.reshape(xa.shape)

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
