"""Automatic dynamic-object masks: the first stage of the removal pipeline.

| module | what |
|---|---|
| `factory` | `build_segmenter(method='auto'|'person'|'motion'|'onnx', ...)` |
| `motion` | moving objects under a still (MOG2) or moving (homography + background) camera |
| `person` | MediaPipe's selfie network on crops around moving regions, gated by motion |
| `onnx_model` | any ONNX semantic-segmentation model with per-pixel class scores |
| `camera` | DIS flow and a RANSAC homography per frame |
| `models` | the model cache and `dgan fetch-models` |
| `video` | `segment_video`: PNG masks and a preview video, written all or nothing |
| `metrics` | DAVIS-style J and boundary F, `dgan segment-eval` |

Every segmenter is causal and stateful: `push(rgb uint8 (H, W, 3)) -> bool (H, W)` per frame in
order (True = dynamic object) and `reset()` between videos. Imports are light: OpenCV and numpy
only (onnxruntime when an ONNX model is used).
"""

from dgan_jax.segmentation.errors import ModelFileError, SegmentationError
from dgan_jax.segmentation.factory import METHODS, build_segmenter
from dgan_jax.segmentation.video import segment_video

__all__ = ["METHODS", "ModelFileError", "SegmentationError", "build_segmenter", "segment_video"]
