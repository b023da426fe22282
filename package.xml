<?xml version="1.0"?>
<package format="3">
  <name>ground_height_corrector</name>
  <version>0.1.0</version>
  <description>
    Corrects the perceived ground height under the next footstep of a biped:
    given the estimated height and its variance, picks the height the walking
    controller should plan for by minimising the expected cost of a reduced
    three-mass robot model over the height error distribution.
  </description>
  <maintainer email="maintainers@users.noreply.example">ground_height_corrector developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 packages the modules import (launch, launch_ros: the launch file). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python libraries, by their rosdep keys. numba: setup.py needs >= 0.59; recording
       needs mcap-ros2-support (a pip key of rosdep, it brings mcap). The MuJoCo
       validation (the `validation` extra) is a pip install: doc/install.md. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>lifecycle_msgs</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>python3-flake8-docstrings</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
