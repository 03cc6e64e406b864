"""
Start the force monitor with the installed paper configuration (``ros2 launch``).

    ros2 launch rps_force_monitor force_monitor.launch.py namespace:=robot1
    ros2 launch rps_force_monitor force_monitor.launch.py params_file:=/path/to/mine.yaml
    ros2 launch rps_force_monitor force_monitor.launch.py autostart:=false

Arguments: ``namespace`` (default none: the node is ``/rps_force_monitor``),
``params_file`` (default the installed ``config/paper_3rps.yaml``) and ``autostart``
(default true: the managed node configures and activates itself; false: it waits
unconfigured for lifecycle transitions). Needs a ROS 2 installation's ``launch`` and
``launch_ros``, which PyPI does not have.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'rps_force_monitor'
EXECUTABLE = 'force_monitor'
CONFIGURATION = os.path.join('config', 'paper_3rps.yaml')


def generate_launch_description():
    """Return the launch description: the monitor in its namespace with its parameters."""
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and of its relative topics'),
        DeclareLaunchArgument('params_file', default_value=os.path.join(share, CONFIGURATION),
                              description='a ROS 2 parameters file for the monitor'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate the managed node at once'),
        Node(package=PACKAGE, executable=EXECUTABLE, namespace=LaunchConfiguration('namespace'),
             parameters=[LaunchConfiguration('params_file'),
                         {'autostart': LaunchConfiguration('autostart')}],
             output='screen', emulate_tty=True),
    ])
