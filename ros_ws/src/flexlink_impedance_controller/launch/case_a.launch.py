"""Case (a) of the paper (k_e = 100 N/m): ``scenario.launch.py`` with ``scenario:=case_a.yaml``.

``ros2 launch flexlink_impedance_controller case_a.launch.py [storage:=sqlite3]
[namespace:=arm1] [use_sim_time:=true] [output:=runs/my_bag]``; the other arguments are
those of ``scenario.launch.py``, which this file includes.
"""

import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """``scenario.launch.py`` of the installed package, scenario ``case_a.yaml``."""
    included = PathJoinSubstitution(
        [FindPackageShare('flexlink_impedance_controller'), 'launch', 'scenario.launch.py'])
    started = time.strftime('%Y%m%d-%H%M%S')
    arguments = [
        DeclareLaunchArgument('storage', default_value='mcap', choices=['mcap', 'sqlite3'],
                              description='bag storage plugin'),
        DeclareLaunchArgument('output', default_value=f'runs/{started}_case_a/bag',
                              description='bag directory to create (never overwritten)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph (empty: root)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              choices=['true', 'false'],
                              description='controller, scenario and recorder on the '
                                          "plant's clock topic"),
    ]
    forwarded = [('storage', LaunchConfiguration('storage')),
                 ('output', LaunchConfiguration('output')),
                 ('namespace', LaunchConfiguration('namespace')),
                 ('use_sim_time', LaunchConfiguration('use_sim_time'))]
    return LaunchDescription(arguments + [
        IncludeLaunchDescription(PythonLaunchDescriptionSource(included),
                                 launch_arguments=[('scenario', 'case_a.yaml')] + forwarded),
    ])
