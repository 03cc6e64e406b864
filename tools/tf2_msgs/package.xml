<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!--
  The messages of ROS 2 Jazzy's tf2_msgs (ros2/geometry2), for environments that take ROS
  from PyPI, which has no tf2_msgs: scripts/build_tf2_msgs.sh builds this package into a
  virtual environment so that rps-force-monitor can publish /tf there. Only the two
  messages; the services and the action of the real package are left out. The type name,
  field names and types, and the constants are the real package's, so the type hash
  (TFMessage: RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087) and
  the wire format are the same, and a subscriber with a ROS distribution's tf2_msgs reads
  it. A ROS installation has the real package: do not build this one there (COLCON_IGNORE
  keeps colcon from finding it in a workspace).
-->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>TFMessage and TF2Error, as ROS 2 Jazzy's tf2_msgs defines them.</description>
  <maintainer email="maintainers@rps-force-monitor.invalid">rps_force_monitor maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
