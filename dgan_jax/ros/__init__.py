"""ROS 1 interface: the `dgan ros` node (rospy), rosbag in and out (`rosbags`), Image <-> numpy.

| module | what |
|---|---|
| `image_msg` | sensor_msgs/Image <-> numpy (padded rows, big-endian; no cv_bridge) |
| `options` | output topics, depth modes, mask sources, the stamp-pairing tolerance |
| `streams` | what the node and the bags share: pairing by stamp, the stream frame source, the
  removal pipeline over a stream with the depth of the removed region |
| `bag` | `read_frames` and `dgan remove --bag` without a ROS install (ROS 1 and ROS 2 bags) |
| `node` | the live node (Debian's rospy, `make ros`); `launch/dgan_remove.launch` starts it |
| `command` | the command-line flags and handlers |
"""
