"""The rclpy layers over the core: the node and the MAVLink bridge."""
