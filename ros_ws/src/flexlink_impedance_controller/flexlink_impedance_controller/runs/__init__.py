"""One run without ROS: its parameters, folder and data, the reference and the compiled engines
(no rclpy)."""
