<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>boost_converter_node</name>
  <version>0.1.0</version>
  <description>Electric damper, full-bridge rectifier, PWM boost converter and battery: what is really harvested, including in the dead zone.</description>
  <maintainer email="maintainers@regen-suspension.invalid">Regen suspension maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>regen_graph</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
