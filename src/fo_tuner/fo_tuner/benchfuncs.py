"""Standard test functions for the optimisers, vectorised over a swarm.

Every function takes ``x`` of shape ``(pop, dim)`` (or ``(dim,)``, treated as one row) and returns
the costs, shape ``(pop,)`` (a 0-d result for a 1-D input is returned as shape ``(1,)``).

Domains are those of the standard benchmark set used by the GWO paper (Mirjalili et al. 2014,
Table 1: F1 sphere, F5 Rosenbrock, F9 Rastrigin, F10 Ackley); the known global minimum is 0 for
all four, at ``x* = 0`` (sphere, Rastrigin, Ackley) and ``x* = 1`` (Rosenbrock).

Three of the four have their optimum at the centre of a symmetric domain, which flatters
algorithms with a centre bias (GWO is known to have one: its leader-centroid move shrinks towards
the centre of the leaders' hull, and ``x* = 0`` is the hull's centre under symmetric
initialisation). ``shifted(fn, offset)`` builds ``x -> fn(x - offset)`` so the same function can be
benchmarked with the optimum moved away from the centre of the domain; the controller-tuning
problem has no reason to have its optimum at the centre of the gain box.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "sphere", "rosenbrock", "rastrigin", "ackley",
    "Benchmark", "BENCHMARKS", "get", "shifted", "shifted_instance",
]


def _rows(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2:
        raise ValueError(f"expected (pop, dim) or (dim,), got shape {x.shape}")
    return x


def sphere(x) -> np.ndarray:
    """F1: sum x_i^2. Domain [-100, 100]^d, minimum 0 at x = 0."""
    x = _rows(x)
    return np.einsum("ij,ij->i", x, x)


def rosenbrock(x) -> np.ndarray:
    """F5: sum_{i<d} 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2. Domain [-30, 30]^d, minimum 0 at x = 1."""
    x = _rows(x)
    a = x[:, 1:] - x[:, :-1] ** 2
    b = x[:, :-1] - 1.0
    return np.sum(100.0 * a * a + b * b, axis=1)


def rastrigin(x) -> np.ndarray:
    """F9: 10 d + sum x_i^2 - 10 cos(2 pi x_i). Domain [-5.12, 5.12]^d, minimum 0 at x = 0."""
    x = _rows(x)
    return 10.0 * x.shape[1] + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x), axis=1)


def ackley(x) -> np.ndarray:
    """F10: -20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos 2 pi x) + 20 + e.

    Domain [-32, 32]^d, minimum 0 at x = 0 (in floating point the value at 0 is ~4.4e-16)."""
    x = _rows(x)
    r = np.sqrt(np.mean(x * x, axis=1))
    c = np.mean(np.cos(2.0 * np.pi * x), axis=1)
    return -20.0 * np.exp(-0.2 * r) - np.exp(c) + 20.0 + np.e


@dataclass(frozen=True)
class Benchmark:
    """A test function with its standard (per-coordinate) domain and known optimum."""

    name: str
    fn: Callable[[np.ndarray], np.ndarray]
    low: float
    high: float
    x_opt: float  # every coordinate of the known minimiser
    f_opt: float = 0.0

    def bounds(self, dim: int) -> tuple[np.ndarray, np.ndarray]:
        return np.full(dim, self.low), np.full(dim, self.high)

    def optimum(self, dim: int) -> np.ndarray:
        return np.full(dim, self.x_opt)

    def __call__(self, x) -> np.ndarray:
        return self.fn(x)


BENCHMARKS: dict[str, Benchmark] = {
    "sphere": Benchmark("sphere", sphere, -100.0, 100.0, 0.0),
    "rosenbrock": Benchmark("rosenbrock", rosenbrock, -30.0, 30.0, 1.0),
    "rastrigin": Benchmark("rastrigin", rastrigin, -5.12, 5.12, 0.0),
    "ackley": Benchmark("ackley", ackley, -32.0, 32.0, 0.0),
}


def get(name: str) -> Benchmark:
    try:
        return BENCHMARKS[name]
    except KeyError:
        raise KeyError(f"unknown benchmark {name!r}; known: {sorted(BENCHMARKS)}") from None


def shifted(fn: Callable[[np.ndarray], np.ndarray], offset) -> Callable[[np.ndarray], np.ndarray]:
    """``x -> fn(x - offset)``: the optimum moves from ``x*`` to ``x* + offset``."""
    off = np.asarray(offset, dtype=np.float64)

    def g(x):
        return fn(_rows(x) - off)

    g.__name__ = f"shifted_{getattr(fn, '__name__', 'fn')}"
    return g


def shifted_instance(bench: Benchmark | str, dim: int, frac: float = 0.4, seed: int = 12345):
    """A reproducible shifted copy of ``bench`` in ``dim`` dimensions.

    The offset is ``U(-frac, frac) * (high - low)`` per coordinate (``numpy.random.default_rng(seed)``),
    so with the default ``frac = 0.4`` the optimum stays inside the domain (for Rosenbrock,
    ``1 + 0.4 * 60 = 25 < 30``). Returns ``(fn, x_opt)``; the minimum is still ``bench.f_opt``."""
    b = get(bench) if isinstance(bench, str) else bench
    off = np.random.default_rng(seed).uniform(-frac, frac, dim) * (b.high - b.low)
    x_opt = b.optimum(dim) + off
    if np.any(x_opt < b.low) or np.any(x_opt > b.high):
        raise ValueError("shift moves the optimum outside the domain; use a smaller frac")
    return shifted(b.fn, off), x_opt
