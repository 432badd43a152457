"""A finished run to numbers: verdicts, metrics, claims, figures and the report; no simulation (no
rclpy).
"""
