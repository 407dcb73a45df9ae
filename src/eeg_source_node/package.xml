<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eeg_source_node</name>
  <version>0.1.0</version>
  <description>WAY-EEG-GAL reader, synthetic stand-in, replay node and Lab Streaming Layer acquisition node.</description>
  <maintainer email="maintainers@bci-copilot.org">BCI copilot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>bci_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>bci_common</exec_depend>
  <exec_depend>bci_data</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pip (requirements.txt), no rosdep key pinned to the tested version: pylsl -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
