<?xml version="1.0"?>
<!-- Makes this folder a ROS package (for roslaunch's pkg="dgan_jax"): put it on
     ROS_PACKAGE_PATH (see launch/dgan_remove.launch). Nothing here is built. -->
<package format="2">
  <name>dgan_jax</name>
  <version>0.1.0</version>
  <description>Dynamic-GAN dynamic-object removal for SLAM: the dgan ros node</description>
  <maintainer email="dgan_jax@example.invalid">dgan_jax</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
</package>
