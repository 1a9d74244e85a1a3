"""A ROS test listener (run as a subprocess): counts the messages of some Image topics and
writes {topic: [header stamps in ns]} as JSON when `--count` of each arrived or at `--timeout`.

python tests/ros_listen.py OUT.json --count N TOPIC ...
"""

import argparse
import json
import time

import rospy
from sensor_msgs.msg import Image


def main():
  parser = argparse.ArgumentParser()
  parser.add_argument("out")
  parser.add_argument("topics", nargs="+")
  parser.add_argument("--count", type=int, required=True)
  parser.add_argument("--timeout", type=float, default=60)
  args = parser.parse_args(rospy.myargv()[1:])
  rospy.init_node("dgan_test_listener", disable_signals=True)
  stamps = {t: [] for t in args.topics}
  subs = [
    rospy.Subscriber(
      t,
      Image,
      lambda m, t=t: stamps[t].append(m.header.stamp.to_nsec()),
      queue_size=1000,
      buff_size=2**26,
    )
    for t in args.topics
  ]
  print("listening", flush=True)
  deadline = time.monotonic() + args.timeout
  while time.monotonic() < deadline and any(len(s) < args.count for s in stamps.values()):
    time.sleep(0.05)
  del subs
  with open(args.out, "w") as f:
    json.dump(stamps, f)
  rospy.signal_shutdown("done")


if __name__ == "__main__":
  main()
