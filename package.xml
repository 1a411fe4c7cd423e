<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seca_ros</name>
  <version>0.2.1</version>
  <description>HIL clutch-torque estimation for a self-energizing clutch actuator (SECA): plant simulator, PI and RISE disturbance observers, MCAP recorder and replay, CAN bridge.</description>
  <maintainer email="seca-ros@example.com">seca_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Only keys rosdep resolves on Jazzy (rosdistro rosdep/base.yaml, rosdep/python.yaml,
       jazzy/distribution.yaml; checked by test/test_rosdep_keys.py). Python packages
       without a key (mcap, zstandard, lz4) are pip installs: see README. -->
  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rich</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
