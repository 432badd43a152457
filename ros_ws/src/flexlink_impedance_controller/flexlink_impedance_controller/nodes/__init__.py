"""The ROS 2 nodes and the graph in one or several processes: the only rclpy users of the package.
"""
