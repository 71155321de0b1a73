<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>regen_graph</name>
  <version>0.1.0</version>
  <description>The graph layer every node of the regenerative suspension simulator stands on: the contract (modes, channel layouts, the actuator law and the command on the wire, no rclpy), the lockstep core (no rclpy), the run totals (no rclpy), the compile policy of the cores' numba kernels (no rclpy), every topic with its type, QoS and codec, the node support and the stop handling.</description>
  <maintainer email="maintainers@regen-suspension.invalid">Regen suspension maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
