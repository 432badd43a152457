"""rosbag2 bags: writing, reading, metadata, repair and the bag command (no rclpy)."""
