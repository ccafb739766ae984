"""ROS 2 nodes of fo_controllers (thin shells over the numerical core)."""
