"""fo_robot_sim: RX-60 plant model, kinematics, trajectories and disturbance (no rclpy here)."""
from .model import Arm

__all__ = ['Arm']
