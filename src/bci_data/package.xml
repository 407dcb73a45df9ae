<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bci_data</name>
  <version>0.1.0</version>
  <description>ROS-free data layer: the WAY-EEG-GAL reader and synthetic stand-in, causal preprocessing, the continuous filtered series, windows and the split.</description>
  <maintainer email="maintainers@bci-copilot.org">BCI copilot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip (requirements.txt), no rosdep key pinned to the tested version: mne -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
