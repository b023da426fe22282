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

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
