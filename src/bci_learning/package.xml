<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bci_learning</name>
  <version>0.1.0</version>
  <description>ROS-free learning stack: the decoder networks and ridge, training, checkpoints and their inference runtime, metrics and timing baselines, experiments, the Ray grid and result tables.</description>
  <maintainer email="maintainers@bci-copilot.org">BCI copilot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>bci_common</exec_depend>  <!-- bci_common.graph only: the graph's constants, ROS-free -->
  <exec_depend>bci_data</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip (requirements.txt), no rosdep key pinned to the tested version: torch, ray -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
