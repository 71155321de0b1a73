<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>road_profile_node</name>
  <version>0.1.0</version>
  <description>ISO 8608 random road profiles published as the elevation under the wheel, block by block in lockstep with the loop; the road node owns /clock and the run.</description>
  <maintainer email="maintainers@regen-suspension.invalid">Regen suspension maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>regen_graph</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
