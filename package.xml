<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>magbrake_sim</name>
  <version>0.1.0</version>
  <description>Hardware-in-the-loop emulator of railway magnetic track brake test rigs:
    supply circuit, electromagnetic (literature, lumped, table, magnetic circuit, 3D FEM) and
    pad-dynamics models, as an in-process simulator and as ROS 2 nodes.</description>
  <maintainer email="magbrake@example.org">magbrake developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>magbrake_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- the iterative FEM backend's algebraic multigrid -->
  <exec_depend>python3-pyamg</exec_depend>
  <!-- fem table on a Dask cluster (the scheduler option); imported only there -->
  <exec_depend>python3-distributed</exec_depend>
  <!-- bags (rig_bridge): pure-Python packages from PyPI (pinned in requirements.txt) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <!-- NI TDMS acquisition files (bag import-acq) -->
  <exec_depend>python3-nptdms-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
