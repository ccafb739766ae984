"""fo_robot_sim: RX-60 plant model, kinematics, trajectories and disturbance (no rclpy here)."""
from .numba_cache import install as _install_numba_cache

_install_numba_cache()      # one numba cache for every install path (before any kernel module)

from .model import Arm  # noqa: E402

__all__ = ['Arm']
