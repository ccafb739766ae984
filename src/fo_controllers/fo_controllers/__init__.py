"""fo_controllers: Oustaloup fractional operators and PID/FOPID/PTID/FOPTID laws (no rclpy here).

Public names: :func:`oustaloup_zpk`, :class:`FractionalOperator` (architecture contract), and
from :mod:`fo_controllers.laws` ``CONTROLLER_TYPES``, ``ControlLaw``, ``control_step``,
``pack_coef``, ``param_names``, ``bounds``, ``candidate_bounds``.
"""
from fo_robot_sim.numba_cache import install as _install_numba_cache

_install_numba_cache()      # one numba cache for every install path (before any kernel module)

from .oustaloup import oustaloup_zpk  # noqa: E402
from .operator import FractionalOperator
from .laws import (CONTROLLER_TYPES, ControlLaw, bounds, candidate_bounds, control_step,
                   new_state, pack_coef, param_names)

__all__ = ['oustaloup_zpk', 'FractionalOperator', 'CONTROLLER_TYPES', 'ControlLaw',
           'control_step', 'pack_coef', 'new_state', 'param_names', 'bounds',
           'candidate_bounds']
