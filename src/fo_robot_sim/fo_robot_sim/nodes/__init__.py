"""ROS 2 nodes of fo_robot_sim (thin shells over the numerical core)."""
