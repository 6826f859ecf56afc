"""The ROS-free core: plain Python + numpy (+ casadi for the MPC). Never imports rclpy."""
