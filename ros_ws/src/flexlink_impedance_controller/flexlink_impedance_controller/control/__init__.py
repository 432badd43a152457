"""What runs every control period: the control-law interface, the laws and the run-time core (no
rclpy).
"""
