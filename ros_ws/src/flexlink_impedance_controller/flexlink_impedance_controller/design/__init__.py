"""Is this design acceptable: pole placement, the sliding surface, the predictor, limits, the
sampled loop, the realised impedance and their text (no rclpy).
"""
