<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>helipad_pose</name>
  <version>0.1.0</version>
  <description>Single-image pose of an ICAO helipad "H" marking (Yang and Tsai 1998, made robust), published for landing.</description>
  <maintainer email="helipad_pose@users.noreply.github.com">helipad_pose developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Runtime dependencies by rosdep key: the ROS interfaces the node and bridge use ... -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- launch/landing.launch.py -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- ... and the Python libraries (keys of rosdistro's rosdep/python.yaml; python-pymavlink
       installs pymavlink with pip). rosbags has no rosdep key: rosdep/helipad_pose.yaml
       defines python3-rosbags-pip (add it to the rosdep sources, see the README). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python-pymavlink</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
