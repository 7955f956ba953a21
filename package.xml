<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dc_servo_friction</name>
  <version>0.1.0</version>
  <description>DC servo drive with LuGre friction, a no-load reference model and a position controller with
    non-model-based friction compensation u_comp = u_hat_A - u_A0 (Dumitriu et al.), as rclpy nodes with
    rosbag2 recording and offline analysis.</description>
  <maintainer email="dev@dc-servo-friction.invalid">dc_servo_friction developers</maintainer>
  <license>Apache-2.0</license>

  <!-- rosdep keys; with pip the same dependencies come pinned from requirements.txt. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- launch/dc_servo.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (bag writing and reading, PyPI only) has no rosdep key: pip installs it from requirements.txt. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
