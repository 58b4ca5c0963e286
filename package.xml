<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vtolft_ros</name>
  <version>0.1.0</version>
  <description>
    Dynamics-estimator based robust fault-tolerant control for VTOL UAV trajectory tracking
    (Xu, Ahn et al., MSSP 2021) as ROS 2 Jazzy nodes: position controller, attitude controller,
    quadrotor plant simulator with rotor faults and wind, MCAP recorder and a scenario CLI.
  </description>
  <maintainer email="maintainer@vtolft-ros.invalid">vtolft_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- placeholder addresses (as the maintainer e-mail): the project has no public home yet -->
  <url type="repository">https://vtolft-ros.invalid/vtolft_ros</url>
  <url type="bugtracker">https://vtolft-ros.invalid/vtolft_ros/issues</url>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- mcap, mcap-ros2-support and foxglove-sdk have no rosdep key: they come from PyPI (setup.py
       install_requires). dask (vtolft sweep on a Dask cluster) is optional, the setup.py extra "dask". -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>shape_msgs</test_depend>
  <test_depend>rmw_dds_common</test_depend>
  <test_depend>python3-websockets</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
