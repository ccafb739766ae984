"""fo_controllers: Oustaloup fractional operators and PID/FOPID/PTID/FOPTID laws (no rclpy here)."""
