<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rompc_core</name>
  <version>0.1.0</version>
  <description>Runtime core of uav-rompc: controller bundle, reduced order estimator, MPC and its QP, control law, wave-off, plant integrator, disturbance and noise models. No rclpy, no CFD.</description>
  <maintainer email="maintainers@uav-rompc.invalid">uav-rompc maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the QP solvers daqp==0.11.0 and osqp==1.1.3 have no rosdep key: pip-installed at
       those pins (pyproject.toml for the venv, docker/Dockerfile for a ROS image) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
