"""The flexlink graph of one scenario, as ``flexlink run SCENARIO --processes`` starts it.

Four nodes: plant (``flexlink_plant``, the time source), controller, scenario and recorder,
each with the parameters ``flexlink run`` gives it (``cli_run.node_parameters``): the paper's
values from ``share/flexlink_plant/config/flexlink.yaml`` for plant and controller (it holds
the recorder flow control of the plant, ``sync.recorder_window``), the scenario file for
scenario and recorder. The scenario
configures plant and controller over their parameter services and ends the run; plant,
controller and recorder then end by themselves (``run.exit_on_end``), the recorder once the
bag holds the last step, and its exit shuts the launch down.

Arguments (``ros2 launch flexlink_impedance_controller scenario.launch.py NAME:=VALUE``):

- ``scenario``: a file name in ``share/flexlink_impedance_controller/scenarios/`` (default
  ``case_a.yaml``) or an absolute path.
- ``storage``: bag storage, ``mcap`` (default) or ``sqlite3``.
- ``output``: bag directory to create (default ``runs/<start time>_launch/bag`` under the
  current directory; a bag is never overwritten).
- ``namespace``: namespace of the whole graph (default empty: the root namespace).
- ``use_sim_time``: ``true`` makes controller, scenario and recorder run on the plant's
  clock topic (default ``false``), in a namespace too (``/clock`` is remapped to the
  graph's own ``clock``); the plant publishes that clock and never uses it.

The node sections of ``flexlink.yaml`` are keyed ``/**/<node>``: they apply in any
``namespace`` as in the root one.
"""

import time

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, GroupAction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node, PushROSNamespace
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """The launch description: arguments, then the four nodes in ``namespace``."""
    storage = LaunchConfiguration('storage')
    output = LaunchConfiguration('output')
    namespace = LaunchConfiguration('namespace')
    sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    scenario_file = PathJoinSubstitution(
        [FindPackageShare('flexlink_impedance_controller'), 'scenarios',
         LaunchConfiguration('scenario')])
    flexlink_yaml = PathJoinSubstitution(
        [FindPackageShare('flexlink_plant'), 'config', 'flexlink.yaml'])
    started = time.strftime('%Y%m%d-%H%M%S')

    # rclpy's time source reads /clock; the plant publishes its clock relative (/clock in the
    # root namespace, /<ns>/clock in a namespace): the remapping points every node on sim
    # time at the clock of its own graph (a no-op in the root namespace).
    own_clock = [('/clock', 'clock')]
    plant = Node(package='flexlink_plant', executable='plant_node', output='screen',
                 parameters=[flexlink_yaml])
    controller = Node(package='flexlink_impedance_controller', executable='controller_node',
                      output='screen', parameters=[flexlink_yaml, {'use_sim_time': sim_time}],
                      remappings=own_clock)
    recorder = Node(package='flexlink_msgs_py', executable='bag_recorder', output='screen',
                    parameters=[{'output': output, 'storage': storage,
                                 'scenario_file': scenario_file, 'use_sim_time': sim_time}],
                    remappings=own_clock)
    scenario_node = Node(package='flexlink_impedance_controller', executable='scenario_node',
                         output='screen',
                         parameters=[{'scenario_file': scenario_file,
                                      'use_sim_time': sim_time}],
                         remappings=own_clock)
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='case_a.yaml',
                              description='scenario file name in share/'
                                          'flexlink_impedance_controller/scenarios/, or an '
                                          'absolute path'),
        DeclareLaunchArgument('storage', default_value='mcap', choices=['mcap', 'sqlite3'],
                              description='bag storage plugin'),
        DeclareLaunchArgument('output', default_value=f'runs/{started}_launch/bag',
                              description='bag directory to create (never overwritten)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph (empty: root)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              choices=['true', 'false'],
                              description='controller, scenario and recorder on the '
                                          "plant's clock topic"),
        GroupAction([PushROSNamespace(namespace), plant, controller, recorder, scenario_node]),
        # Plant, controller and recorder end by themselves after the scenario's end event
        # (run.exit_on_end); the recorder last, once the bag holds the last step.
        RegisterEventHandler(OnProcessExit(target_action=recorder,
                                           on_exit=[EmitEvent(event=Shutdown(
                                               reason='bag complete'))])),
    ])
