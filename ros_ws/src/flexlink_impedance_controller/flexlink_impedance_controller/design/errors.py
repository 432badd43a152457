"""The one error of the design room (no rclpy)."""

from flexlink_msgs_py.errors import InputError

__all__ = ['DesignError']


class DesignError(InputError):
    """A controller setting or a sliding-surface design is refused; the message says why."""
