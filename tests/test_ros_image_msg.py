"""sensor_msgs/Image <-> numpy against messages built byte by byte here (padded rows, big-endian)."""

import types

import numpy as np
import pytest

from dgan_jax.removal.errors import InputError
from dgan_jax.ros import image_msg


def message(pixels: np.ndarray, encoding: str, *, pad: int = 0, big: bool = False, as_bytes=True):
  """An Image message: each row's bytes (in the byte order asked for) then `pad` junk bytes."""
  h, w = pixels.shape[:2]
  ordered = pixels.astype(pixels.dtype.newbyteorder(">" if big else "<"))
  rows = [ordered[r].tobytes() + bytes([0xAB] * pad) for r in range(h)]
  data = b"".join(rows)
  return types.SimpleNamespace(
    height=h,
    width=w,
    encoding=encoding,
    is_bigendian=int(big),
    step=len(rows[0]),
    data=data if as_bytes else np.frombuffer(data, np.uint8),
  )


@pytest.fixture
def rgb():
  return np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)


@pytest.mark.parametrize("pad", [0, 3])
@pytest.mark.parametrize("as_bytes", [True, False])  # rospy sends bytes, rosbags a uint8 array
def test_colour_encodings_come_out_as_rgb(rgb, pad, as_bytes):
  r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
  alpha = np.full_like(r, 77)
  cases = {
    "rgb8": np.dstack([r, g, b]),
    "bgr8": np.dstack([b, g, r]),
    "rgba8": np.dstack([r, g, b, alpha]),
    "bgra8": np.dstack([b, g, r, alpha]),
  }
  for encoding, pixels in cases.items():
    msg = message(pixels, encoding, pad=pad, as_bytes=as_bytes)
    np.testing.assert_array_equal(image_msg.rgb_from_msg(msg, "/cam"), rgb, err_msg=encoding)
  mono = message(g, "mono8", pad=pad, as_bytes=as_bytes)
  np.testing.assert_array_equal(image_msg.rgb_from_msg(mono, "/cam"), np.dstack([g, g, g]))


@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("pad", [0, 2])
def test_depth_in_metres_from_32fc1_and_16uc1(big, pad):
  rng = np.random.default_rng(1)
  mm = rng.integers(0, 10000, (4, 6)).astype(np.uint16)
  got = image_msg.depth_from_msg(message(mm, "16UC1", pad=pad, big=big), "/depth")
  np.testing.assert_allclose(got, mm.astype(np.float64) / 1000.0, rtol=1e-6)
  metres = rng.uniform(0.3, 8.0, (4, 6)).astype(np.float32)
  metres[0, 0] = np.nan
  got = image_msg.depth_from_msg(message(metres, "32FC1", pad=pad, big=big), "/depth")
  assert got.dtype == np.float32
  np.testing.assert_array_equal(got, metres)


def test_mask_is_non_zero():
  values = np.array([[0, 1, 255], [0, 0, 9]], np.uint8)
  got = image_msg.mask_from_msg(message(values, "mono8", pad=1), "/mask")
  np.testing.assert_array_equal(got, values != 0)


def test_unsupported_encoding_names_topic_encoding_and_supported():
  msg = message(np.zeros((2, 2, 2), np.uint8), "yuv422")
  with pytest.raises(
    InputError,
    match=r"/camera/rgb/image_color: encoding 'yuv422' .*colour.*"
    r"supported: rgb8, bgr8, rgba8, bgra8, mono8",
  ):
    image_msg.rgb_from_msg(msg, "/camera/rgb/image_color")
  with pytest.raises(InputError, match=r"/d: encoding 'rgb8' .*depth.*supported: 32FC1, 16UC1"):
    image_msg.depth_from_msg(message(np.zeros((2, 2, 3), np.uint8), "rgb8"), "/d")


def test_truncated_buffer_is_an_input_error(rgb):
  msg = message(rgb, "rgb8")
  msg.data = msg.data[:-5]
  with pytest.raises(InputError, match="/cam: rgb8 image 7x5 with step 21"):
    image_msg.rgb_from_msg(msg, "/cam")


def decode_fields(fields: dict, dtype, channels: int) -> np.ndarray:
  """Plain numpy decoding of written fields (little-endian, `step` bytes a row)."""
  assert fields["is_bigendian"] == 0
  rows = np.asarray(fields["data"], np.uint8).reshape(fields["height"], fields["step"])
  return rows.view(np.dtype(dtype).newbyteorder("<")).reshape(
    fields["height"], fields["width"], channels
  )


def test_written_fields_decode_independently(rgb):
  np.testing.assert_array_equal(decode_fields(image_msg.rgb_fields(rgb), np.uint8, 3), rgb)
  bgra = decode_fields(image_msg.rgb_fields(rgb, "bgra8"), np.uint8, 4)
  np.testing.assert_array_equal(bgra[..., :3], rgb[..., ::-1])
  assert (bgra[..., 3] == 255).all()
  metres = np.array([[0.0, 1.2345], [np.nan, 65.6]], np.float32)
  mm = decode_fields(image_msg.depth_fields(metres, "16UC1"), np.uint16, 1)[..., 0]
  np.testing.assert_array_equal(mm, [[0, 1234], [0, 65535]])  # rounded, NaN -> 0, clipped
  f = decode_fields(image_msg.depth_fields(metres, "32FC1"), np.float32, 1)[..., 0]
  np.testing.assert_array_equal(f, metres)
  mask = np.array([[True, False]])
  np.testing.assert_array_equal(
    decode_fields(image_msg.mask_fields(mask), np.uint8, 1)[..., 0], [[255, 0]]
  )


def test_16uc1_round_trip_is_exact():
  mm = np.arange(0, 65536, 7, dtype=np.uint16).reshape(1, -1)
  metres = image_msg.depth_from_msg(message(mm, "16UC1"), "/d")
  back = decode_fields(image_msg.depth_fields(metres, "16UC1"), np.uint16, 1)[..., 0]
  np.testing.assert_array_equal(back, mm)
