"""Case (a) of the paper (k_e = 100 N/m): ``scenario.launch.py`` with ``scenario:=case_a.yaml``.

``ros2 launch flexlink_impedance_controller case_a.launch.py [storage:=sqlite3]
[namespace:=arm1] [use_sim_time:=true] [output:=runs/my_bag]``; the other arguments are
those of ``scenario.launch.py``, which this file includes.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

#: Arguments passed through to ``scenario.launch.py``, with their defaults there.
FORWARDED = {'storage': 'mcap', 'namespace': '', 'use_sim_time': 'false'}


def generate_launch_description():
    """``scenario.launch.py`` of the installed package, scenario ``case_a.yaml``."""
    included = PathJoinSubstitution(
        [FindPackageShare('flexlink_impedance_controller'), 'launch', 'scenario.launch.py'])
    arguments = [DeclareLaunchArgument(name, default_value=default)
                 for name, default in FORWARDED.items()]
    forwarded = [(name, LaunchConfiguration(name)) for name in FORWARDED]
    return LaunchDescription(arguments + [
        IncludeLaunchDescription(PythonLaunchDescriptionSource(included),
                                 launch_arguments=[('scenario', 'case_a.yaml')] + forwarded),
    ])
