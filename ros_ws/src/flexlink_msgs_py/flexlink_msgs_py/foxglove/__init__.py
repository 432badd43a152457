"""The Foxglove WebSocket protocol: the ROS-free server of live graphs and bags (no rclpy)."""
