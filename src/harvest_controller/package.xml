<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>harvest_controller</name>
  <version>0.1.0</version>
  <description>Chooses regenerative, active or passive mode from the road roughness estimate, the battery state of charge and the user's preference.</description>
  <maintainer email="maintainers@regen-suspension.invalid">Regen suspension maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>regen_graph</exec_depend>
  <exec_depend>road_profile_node</exec_depend>
  <exec_depend>quarter_car_node</exec_depend>
  <exec_depend>boost_converter_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
