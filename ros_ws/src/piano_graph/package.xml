<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piano_graph</name>
  <version>0.1.0</version>
  <description>The graph's plumbing: topic names and types, QoS, GoalWindow and parameter conversions, player topics, process runner and launch files.</description>
  <maintainer email="pianist@example.org">pianist developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>piano_interfaces</exec_depend>
  <exec_depend>piano_score</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Python packages that rosdep does not know (mujoco, dm-control, torch, mido, mcap,
       gymnasium): requirements.txt at the repository root. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
