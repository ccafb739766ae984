"""fo_tuner: episode engine, optimisers, tuning CLI, reproduction report (no rclpy in the core)."""
from fo_robot_sim.numba_cache import install as _install_numba_cache

_install_numba_cache()      # one numba cache for every install path (before any kernel module)
