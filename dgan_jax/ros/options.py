"""The choices the ROS node and `dgan remove --bag` share (no heavy imports: the CLI reads them)."""

# The output topics (ORB-SLAM3's RGB-D node subscribes to OUT_COLOR and OUT_DEPTH by remapping).
OUT_COLOR = "/dgan/rgb/image"
OUT_MASK = "/dgan/mask"
OUT_DEPTH = "/dgan/depth/image"
OUT_CONFIDENCE = "/dgan/depth/confidence"

# The removed region's depth: 'zero' (0 = no depth, as ORB-SLAM reads it), or 'complete'
# (carried from the past frames' background, `dgan_jax.removal.depth`).
DEPTH_MODES = ("zero", "complete")
# Where masks come from: a segmenter run on each frame, or a mono8 mask topic paired by stamp.
MASK_SOURCES = ("auto", "fused", "person", "motion", "topic")

# TUM's associate.py pairs colour and depth within 20 ms; a RealSense's aligned depth has the
# colour's stamp exactly.
PAIR_TOLERANCE_NS = 20_000_000
