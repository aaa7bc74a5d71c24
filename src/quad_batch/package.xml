<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quad_batch</name>
  <version>0.1.0</version>
  <description>The batched N-vehicle engine of quad_sosm (plant, motors, motion capture and the controllers compiled with numba; no ROS) and the campaign runner that flies chunks of a batch on a process pool or a Dask cluster.</description>
  <maintainer email="quad-sosm@example.org">quad_sosm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>quad_common</exec_depend>
  <exec_depend>quad_sosm_control</exec_depend>
  <exec_depend>quad_sim_node</exec_depend>
  <exec_depend>quad_bridge</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
