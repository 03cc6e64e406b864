"""
Start the force monitor, a managed (lifecycle) node, for ``ros2 launch``.

    ros2 launch rps_force_monitor force_monitor.launch.py namespace:=robot1
    ros2 launch rps_force_monitor force_monitor.launch.py params_file:=/path/to/mine.yaml
    ros2 launch rps_force_monitor force_monitor.launch.py autostart:=false use_sim_time:=true
    ros2 launch rps_force_monitor force_monitor.launch.py joint_states:=/arm/joint_states

Arguments: ``namespace`` (default none: the node is ``/rps_force_monitor``),
``params_file`` (default the installed ``config/paper_3rps.yaml``), ``autostart``
(default true: the node configures and activates itself; false: it waits unconfigured
for a lifecycle manager's transitions), ``use_sim_time`` (default false) and the two
inputs' remappings ``joint_states`` and ``platform_wrench`` (defaults: the relative
names, in the namespace). Needs a ROS 2 installation's ``launch`` and ``launch_ros``,
which PyPI does not have.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'rps_force_monitor'
EXECUTABLE = 'force_monitor'
NODE_NAME = 'rps_force_monitor'
CONFIGURATION = os.path.join('config', 'paper_3rps.yaml')
INPUTS = ('joint_states', 'platform_wrench')


def generate_launch_description():
    """Return the launch description: the managed monitor in its namespace, with its inputs."""
    share = get_package_share_directory(PACKAGE)
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and of its relative topics'),
        DeclareLaunchArgument('params_file', default_value=os.path.join(share, CONFIGURATION),
                              description='a ROS 2 parameters file for the monitor'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate the managed node at once; '
                              'false: wait unconfigured for lifecycle transitions'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='take the time from /clock'),
        *[DeclareLaunchArgument(topic, default_value=topic,
                                description=f'the topic the node reads as {topic}')
          for topic in INPUTS],
    ]
    node = LifecycleNode(
        package=PACKAGE, executable=EXECUTABLE, name=NODE_NAME,
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file'), {
            'autostart': ParameterValue(LaunchConfiguration('autostart'), value_type=bool),
            'use_sim_time': ParameterValue(LaunchConfiguration('use_sim_time'),
                                           value_type=bool)}],
        remappings=[(topic, LaunchConfiguration(topic)) for topic in INPUTS],
        output='screen', emulate_tty=True)
    return LaunchDescription([*arguments, node])
