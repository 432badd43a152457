"""The plant node: the only rclpy user of the package."""
