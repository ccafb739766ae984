"""ROS 2 nodes of fo_tuner (thin shells over the numerical core)."""
