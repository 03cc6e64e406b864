<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rps_force_monitor</name>
  <version>0.6.0</version>
  <description>
    Runtime force monitoring of a 3-RPS parallel mechanism: actuator forces and the reaction
    wrench of every revolute, prismatic and spherical joint, by the screw-theory
    force-decoupling method of Zhao, Liu and Huang. Live node, rosbag replay and a one-shot
    solver share one core.
  </description>
  <maintainer email="maintainers@rps-force-monitor.invalid">rps_force_monitor maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- From pip only, as setup.py declares them (README, "Installing it elsewhere"):
       rosbags (>=0.11,<0.12), apsw and lz4, with which rps-force-replay reads and writes bags,
       have no rosdep key that pins what the package needs; numba must be >=0.60, newer
       than some distributions' python3-numba; rainflow (>=3.2,<4, the tests' reference
       for the fatigue counts) is in setup.py's test extra and has no rosdep key. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- launch/force_monitor.launch.py, for ros2 launch (not on PyPI) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>python3-mypy</test_depend>
  <test_depend>python3-packaging</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <!-- From pip only, with no rosdep key: each test that needs one of these skips without
       it, saying which (test/helpers.py PIP_ONLY): rainflow (the fatigue counts'
       reference), mcap and mcap-ros2-support (Foxglove's readers of the output bags),
       pyarrow (fleet.parquet), zstandard (mcap's zstd); pin (Pinocchio, the dynamics
       reference) and ray (the fleet's Ray workers) are skipped likewise. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
