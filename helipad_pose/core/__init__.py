"""The algorithm, ROS-free: numpy and OpenCV only (no rclpy, no message packages)."""
