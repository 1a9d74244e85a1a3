"""ROS 1 interface: the `dgan ros` node (rospy), rosbag in and out (`rosbags`), Image <-> numpy.

`image_msg` converts sensor_msgs/Image, `streams` is what the node and the bags share, `bag`
reads and writes bags without a ROS install, `node` is the live node (Debian's rospy: `make ros`).
"""
