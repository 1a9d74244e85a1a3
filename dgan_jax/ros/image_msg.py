"""sensor_msgs/Image <-> numpy, without cv_bridge: the one conversion of the node and the bags.

A message is anything with the Image fields (`height`, `width`, `encoding`, `is_bigendian`,
`step`, `data`): a rospy message (`data` is bytes) or a rosbags one (`data` is a uint8 array).
Rows may be padded (`step` > width * bytes per pixel) and multi-byte pixels may be big-endian;
both are honoured on reading. Written images are tightly packed and little-endian.

Colour comes out as uint8 RGB (H, W, 3), depth in metres as float32 (H, W) (0 or NaN = no
depth, as the camera sent it), masks as bool (H, W).
"""

from __future__ import annotations

import numpy as np

from dgan_jax.removal.errors import InputError

# encoding -> (numpy dtype, channels); the channel order of colour is handled by `rgb_from_msg`.
COLOR_ENCODINGS = {
  "rgb8": (np.uint8, 3),
  "bgr8": (np.uint8, 3),
  "rgba8": (np.uint8, 4),
  "bgra8": (np.uint8, 4),
  "mono8": (np.uint8, 1),
}
DEPTH_ENCODINGS = {"32FC1": (np.float32, 1), "16UC1": (np.uint16, 1)}  # metres, millimetres
MASK_ENCODINGS = {"mono8": (np.uint8, 1), "8UC1": (np.uint8, 1)}  # non-zero = remove
MM_PER_M = 1000.0  # 16UC1 depth (REP 118)


def _unsupported(topic: str, encoding: str, what: str, supported) -> InputError:
  return InputError(
    f"{topic}: encoding {encoding!r} is not supported for {what}; supported: {', '.join(supported)}"
  )


def image_array(msg, topic: str, what: str, supported: dict) -> np.ndarray:
  """The pixels of an Image message as (H, W, channels) in native byte order.

  Raises:
    InputError: an encoding not in `supported`, or a buffer too short for its height and step
      (the topic named).
  """
  if msg.encoding not in supported:
    raise _unsupported(topic, msg.encoding, what, supported)
  dtype, channels = supported[msg.encoding]
  dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
  row_bytes = msg.width * channels * dtype.itemsize
  buffer = (
    np.frombuffer(msg.data, np.uint8)
    if isinstance(msg.data, (bytes, bytearray))
    else np.asarray(msg.data, np.uint8)
  )
  if msg.step < row_bytes or buffer.size < msg.height * msg.step:
    raise InputError(
      f"{topic}: {msg.encoding} image {msg.width}x{msg.height} with step "
      f"{msg.step} needs {msg.height * max(msg.step, row_bytes)} bytes, has "
      f"{buffer.size}"
    )
  rows = buffer[: msg.height * msg.step].reshape(msg.height, msg.step)[:, :row_bytes]
  pixels = np.ascontiguousarray(rows).view(dtype).reshape(msg.height, msg.width, channels)
  return pixels.astype(dtype.newbyteorder("="), copy=False)


def rgb_from_msg(msg, topic: str) -> np.ndarray:
  """uint8 RGB (H, W, 3) of a colour Image (rgb8, bgr8, rgba8, bgra8 or mono8)."""
  pixels = image_array(msg, topic, "colour", COLOR_ENCODINGS)
  if msg.encoding == "mono8":
    return np.repeat(pixels, 3, axis=2)
  rgb = pixels[..., :3]
  return np.ascontiguousarray(rgb[..., ::-1] if msg.encoding.startswith("bgr") else rgb)


def depth_from_msg(msg, topic: str) -> np.ndarray:
  """float32 depth (H, W) in metres of a 32FC1 (metres) or 16UC1 (millimetres) Image."""
  pixels = image_array(msg, topic, "depth", DEPTH_ENCODINGS)[..., 0]
  if msg.encoding == "16UC1":
    return pixels.astype(np.float32) / np.float32(MM_PER_M)
  return pixels


def mask_from_msg(msg, topic: str) -> np.ndarray:
  """bool (H, W) of a mono8 mask Image (non-zero = remove)."""
  return image_array(msg, topic, "masks", MASK_ENCODINGS)[..., 0] != 0


def _fields(pixels: np.ndarray, encoding: str) -> dict:
  pixels = np.ascontiguousarray(pixels.astype(pixels.dtype.newbyteorder("<"), copy=False))
  height, width = pixels.shape[:2]
  return {
    "height": height,
    "width": width,
    "encoding": encoding,
    "is_bigendian": 0,
    "step": pixels.nbytes // height,
    "data": pixels.reshape(-1).view(np.uint8),
  }


def rgb_fields(rgb: np.ndarray, encoding: str = "rgb8") -> dict:
  """The Image fields (data: uint8 array) of uint8 RGB (H, W, 3) in a colour encoding."""
  if encoding not in COLOR_ENCODINGS:
    raise _unsupported("output", encoding, "colour", COLOR_ENCODINGS)
  rgb = np.asarray(rgb, np.uint8)
  if encoding == "mono8":
    import cv2

    return _fields(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), encoding)
  pixels = rgb[..., ::-1] if encoding.startswith("bgr") else rgb
  if encoding.endswith("a8"):
    pixels = np.concatenate([pixels, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)
  return _fields(pixels, encoding)


def depth_fields(depth_m: np.ndarray, encoding: str) -> dict:
  """The Image fields of depth in metres, as 32FC1 (metres) or 16UC1 (millimetres, rounded)."""
  if encoding not in DEPTH_ENCODINGS:
    raise _unsupported("output", encoding, "depth", DEPTH_ENCODINGS)
  depth_m = np.asarray(depth_m, np.float32)
  if encoding == "16UC1":
    mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * MM_PER_M)
    return _fields(np.clip(mm, 0, np.iinfo(np.uint16).max).astype(np.uint16), encoding)
  return _fields(depth_m, encoding)


def mask_fields(mask: np.ndarray) -> dict:
  """The Image fields of a bool mask as mono8 (255 = removed)."""
  return _fields(np.where(np.asarray(mask, bool), 255, 0).astype(np.uint8), "mono8")


def confidence_fields(confidence: np.ndarray) -> dict:
  """The Image fields of a depth confidence in [0, 1] as 32FC1."""
  return _fields(np.asarray(confidence, np.float32), "32FC1")
