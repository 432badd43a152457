"""What a scenario file says and the schedule it gives (no rclpy)."""
