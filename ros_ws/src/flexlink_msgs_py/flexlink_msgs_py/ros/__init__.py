"""The rclpy glue shared by the nodes: wire codec, executors, QoS, parameters."""
