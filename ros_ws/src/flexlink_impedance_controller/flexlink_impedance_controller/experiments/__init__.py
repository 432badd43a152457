"""Many runs or designs: the stability map, the simulated sweeps and the tuner (no rclpy)."""
