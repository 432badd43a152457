"""rclpy QoS of the topic contract (the ROS side of :mod:`flexlink_msgs_py.contract`)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flexlink_msgs_py.contract import QOS_DEPTH

__all__ = ['qos_profile']


def qos_profile() -> QoSProfile:
    """Reliable, volatile, keep-last ``QOS_DEPTH`` profile used for every contract topic."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
