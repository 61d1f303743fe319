<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dcmotor_ros</name>
  <version>0.1.0</version>
  <description>Simulated hardware-in-the-loop velocity control of a DC motor: a motor simulator at
    the PWM rate, a cascade PID controller tunable through parameter services, and a genetic
    algorithm tuner that scores recorded step responses.</description>
  <maintainer email="dev@dcmotor-ros.invalid">dcmotor_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the nodes and dcmotor -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <!-- launch/hil.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python libraries, by rosdep key.  python3-numba resolves on Debian but has no Ubuntu
       noble (Jazzy) entry in rosdep's python.yaml, and rosbags (>= 0.11.9, < 0.12) has no
       rosdep key: there `pip install numba rosbags==0.11.9` (setup.py lists both). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
