"""Case (a) of the paper (k_e = 100 N/m): ``scenario.launch.py`` with ``scenario:=case_a.yaml``.

``ros2 launch flexlink_impedance_controller case_a.launch.py [storage:=sqlite3]
[namespace:=arm1] [use_sim_time:=true] [output:=runs/my_bag]``: the arguments are those of
``scenario.launch.py``, which this file includes (command-line arguments reach an included
file's declarations; only the scenario is fixed here).
"""

from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """``scenario.launch.py`` of the installed package, scenario ``case_a.yaml``."""
    included = PathJoinSubstitution(
        [FindPackageShare('flexlink_impedance_controller'), 'launch', 'scenario.launch.py'])
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(included),
                                 launch_arguments=[('scenario', 'case_a.yaml')]),
    ])
