<?xml version="1.0"?>
<!-- dgan ros: a camera's colour (and aligned depth) with the dynamic objects removed, published
     on /dgan/rgb/image, /dgan/mask, /dgan/depth/image and /dgan/depth/confidence with the
     camera's stamps and frame ids.

     ROS_PACKAGE_PATH=$(python -c 'import dgan_jax.ros, os; print(os.path.dirname(dgan_jax.ros.__file__))') \
     DGAN_PYTHON=$(which python) roslaunch dgan_remove.launch [color:=... depth:=... masks:=motion]

     Then run ORB-SLAM3's RGB-D node on the outputs instead of the camera:
     rosrun ORB_SLAM3 RGBD VOC SETTINGS /camera/rgb/image_raw:=/dgan/rgb/image \
       /camera/depth_registered/image_raw:=/dgan/depth/image -->
<launch>
  <arg name="color" default="/camera/rgb/image_color" doc="the colour sensor_msgs/Image topic"/>
  <arg name="depth" default="/camera/depth/image" doc="the aligned depth topic (32FC1 m or 16UC1 mm)"/>
  <arg name="use_depth" default="true" doc="subscribe to depth and publish /dgan/depth/*"/>
  <arg name="mask" default="/camera/mask" doc="a mono8 mask topic, with masks:=topic"/>
  <arg name="masks" default="auto" doc="auto | person | motion | topic"/>
  <arg name="method" default="dgan" doc="dgan | propagate | telea"/>
  <arg name="checkpoint" default="" doc="model checkpoint (empty: the shipped model)"/>
  <arg name="size" default="" doc="model WIDTHxHEIGHT (empty: the model's)"/>
  <arg name="depth_mode" default="zero" doc="zero | complete: the removed region's depth"/>
  <arg name="queue_size" default="0" doc="frames waiting at most, older ones dropped (0: config.online.queue_size, 2)"/>
  <arg name="backend" default="auto" doc="auto | jax | onnx: where the model runs"/>
  <arg name="prefetch" default="1" doc="0 | 1 | 2: read-ahead threads before the model"/>
  <arg name="publish_thread" default="true" doc="publish on a thread of its own (overlaps the next frame)"/>
  <arg name="reconnect" default="0" doc="seconds to wait for a roscore that went away (0: exit)"/>
  <arg name="reproject" default="false" doc="with depth: fill from past RGB-D frames (causal reprojection)"/>
  <arg name="camera_info" default="/camera/rgb/camera_info" doc="the intrinsics for reproject"/>

  <node name="dgan_remove" pkg="dgan_jax" type="dgan_ros" output="screen" required="true">
    <remap from="color" to="$(arg color)"/>
    <remap from="depth" to="$(arg depth)"/>
    <remap from="mask" to="$(arg mask)"/>
    <remap from="camera_info" to="$(arg camera_info)"/>
    <param name="depth" value="$(arg use_depth)"/>
    <param name="masks" value="$(arg masks)"/>
    <param name="method" value="$(arg method)"/>
    <param name="checkpoint" value="$(arg checkpoint)"/>
    <param name="size" value="$(arg size)"/>
    <param name="depth_mode" value="$(arg depth_mode)"/>
    <param name="queue_size" value="$(arg queue_size)"/>
    <param name="backend" value="$(arg backend)"/>
    <param name="prefetch" value="$(arg prefetch)"/>
    <param name="publish_thread" value="$(arg publish_thread)"/>
    <param name="reconnect" value="$(arg reconnect)"/>
    <param name="reproject" value="$(arg reproject)"/>
  </node>
</launch>
