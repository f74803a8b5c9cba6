<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piano_expert</name>
  <version>0.1.0</version>
  <description>The scripted pianist: fingering-driven planning, IK acting, forearm model and search, expert_node and the demonstration recorder.</description>
  <maintainer email="pianist@example.org">pianist developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>piano_interfaces</exec_depend>
  <exec_depend>piano_graph</exec_depend>
  <exec_depend>piano_score</exec_depend>
  <exec_depend>piano_sim</exec_depend>
  <exec_depend>piano_eval</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- Python packages that rosdep does not know (mujoco, dm-control, torch, mido, mcap,
       gymnasium): requirements.txt at the repository root. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
