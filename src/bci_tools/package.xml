<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bci_tools</name>
  <version>0.1.0</version>
  <description>Tools for the graph's topics: topic list/echo/hz, a capturing subscriber, the MCAP recorder.</description>
  <maintainer email="maintainers@bci-copilot.org">BCI copilot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>bci_interfaces</exec_depend>
  <exec_depend>bci_common</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
