"""fo_tuner: episode engine, optimisers, tuning CLI, reproduction report (no rclpy in the core)."""
