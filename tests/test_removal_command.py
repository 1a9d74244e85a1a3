"""`dgan remove` (dgan_jax/removal/command.py, run.py): methods, flags, output, clear errors."""

import os
import re

import cv2
import numpy as np
import pytest
from removal_helpers import (
  clip,
  cross_dilate,
  init_generator,
  panning_clip,
  prior_config,
  read_pngs,
  tiny_config,
  write_images,
  write_video,
)

from dgan_jax import removal
from dgan_jax.cli import main
from dgan_jax.removal.prior import propagate_offline
from dgan_jax.removal.propagation import CausalPropagator, propagate


def save_checkpoint(tmp_path_factory, config):
  from dgan_jax.checkpoints import save_model_checkpoint

  path = str(tmp_path_factory.mktemp("ckpt") / "model")
  save_model_checkpoint(path, {"generator": init_generator(config)}, config)
  return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
  return save_checkpoint(tmp_path_factory, tiny_config())


@pytest.fixture(scope="module")
def prior_checkpoint(tmp_path_factory):
  return save_checkpoint(tmp_path_factory, prior_config())


def frame_folder(tmp_path, frames, masks, palette=False):
  write_images(tmp_path / "frames", frames)
  write_images(
    tmp_path / "masks", masks.astype(np.uint8) * (1 if palette else 255), palette=palette
  )
  return ["--frames", str(tmp_path / "frames"), "--masks", str(tmp_path / "masks")]


def stage_rows(printed):
  """{stage: (ms/frame, share %)} of the timing table at the end of the output."""
  lines = printed.splitlines()
  start = max(i for i, line in enumerate(lines) if line.split() == ["stage", "ms/frame", "share"])
  rows = [line.split() for line in lines[start + 1 :] if line.endswith("%")]
  return {row[0]: (float(row[1]), float(row[2].rstrip("%"))) for row in rows}


def assert_input_error(capsys, pattern: str, argv: list) -> None:
  """`dgan ARGV` exits 2 with `dgan remove: error: ...` matching `pattern`, and no traceback."""
  assert main(argv) == 2
  err = capsys.readouterr().err
  message = err[err.index("dgan remove: error: ") :]  # after the progress bar, if one started
  assert re.search(pattern, message), err
  assert "Traceback" not in err


def test_size_and_dilate_flags(checkpoint, tmp_path, capsys):
  config = removal.resolve_config([], checkpoint, (128, 64), 3)
  assert (config.model.width, config.model.height, config.inference.dilate) == (128, 64, 3)
  args = frame_folder(tmp_path, *clip(2, 16, 16)) + [
    "--checkpoint",
    checkpoint,
    "--out",
    str(tmp_path / "o"),
  ]
  assert_input_error(
    capsys, "height must be a multiple of 64", ["remove", *args, "--size", "64x40"]
  )
  assert main(["remove", *args, "--size", "64by40"]) == 2  # one line: --size must look like ...
  assert main(["remove", *args, "--dilate", "-1"]) == 2
  assert not os.path.exists(tmp_path / "o")


def test_remove_frames_folder_to_pngs_with_stage_table(checkpoint, tmp_path, capsys):
  frames, masks = clip(6, height=40, width=72, seed=4)
  out = tmp_path / "out"
  assert (
    main(
      [
        "remove",
        *frame_folder(tmp_path, frames, masks, palette=True),
        "--checkpoint",
        checkpoint,
        "--out",
        str(out),
        "--dilate",
        "2",
      ]
    )
    == 0
  )
  got = read_pngs(out, 6)
  dil = cross_dilate(masks, 2)
  np.testing.assert_array_equal(got[~dil], frames[~dil])
  assert (got[dil] != frames[dil]).mean() > 0.5
  assert not os.path.exists(str(out) + ".partial")
  rows = stage_rows(capsys.readouterr().err)
  assert set(rows) == {
    "read",
    "masks",
    "letterbox",
    "compile",
    "refine",
    "composite",
    "write",
    "total",
  }
  assert abs(sum(share for name, (_, share) in rows.items() if name != "total") - 100) < 0.5
  assert rows["total"][0] > 0


def test_methods_propagate_and_telea_need_no_model(tmp_path, capsys):
  frames, masks = panning_clip(7, height=40, width=72, seed=5)
  args = frame_folder(tmp_path, frames, masks)
  dil = cross_dilate(masks, 2)
  want = {
    "propagate": propagate_offline(frames, dil).frames,  # the default mode
    "telea": np.stack(
      [cv2.inpaint(f, m.astype(np.uint8), 3, cv2.INPAINT_TELEA) for f, m in zip(frames, dil)]
    ),
  }
  for method in ("propagate", "telea"):
    out = tmp_path / method
    assert main(["remove", *args, "--method", method, "--dilate", "2", "--out", str(out)]) == 0
    np.testing.assert_array_equal(read_pngs(out, 7), want[method])
    assert method in stage_rows(capsys.readouterr().err)
  out = tmp_path / "online"
  assert (
    main(["remove", *args, "--method", "propagate", "--online", "--dilate", "2", "--out", str(out)])
    == 0
  )
  propagator = CausalPropagator()
  causal = np.stack([propagator.push(f, m)[0] for f, m in zip(frames, dil)])
  np.testing.assert_array_equal(read_pngs(out, 7), causal)
  printed = capsys.readouterr().err
  assert "mean" in printed and "p95" in printed and "propagate" in stage_rows(printed)


def test_propagate_in_the_direct_mode_is_propagate_direct(tmp_path, capsys):
  from dgan_jax.propagation_config import propagation_config
  from dgan_jax.removal.direct import params_from_section, propagate_direct

  frames, masks = panning_clip(7, height=40, width=72, seed=5)
  args = frame_folder(tmp_path, frames, masks)
  dil = cross_dilate(masks, 2)
  section = propagation_config({"mode": "direct"})
  want = propagate_direct(frames, dil, params_from_section(section), section).frames
  out = tmp_path / "direct"
  run = ["remove", *args, "--method", "propagate", "--dilate", "2"]
  assert main([*run, "--config.propagation.mode=direct", "--out", str(out)]) == 0
  np.testing.assert_array_equal(read_pngs(out, 7), want)
  assert not np.array_equal(want, propagate(frames, dil).frames)  # not the chained mode's
  # Online removal propagates causally (chained) whatever the offline mode.
  online = {}
  for mode in ("direct", "chained"):
    online[mode] = tmp_path / f"online_{mode}"
    flag = f"--config.propagation.mode={mode}"
    assert main([*run, flag, "--online", "--out", str(online[mode])]) == 0
  np.testing.assert_array_equal(read_pngs(online["direct"], 7), read_pngs(online["chained"], 7))
  capsys.readouterr()


def test_remove_with_a_prior_checkpoint(prior_checkpoint, tmp_path, capsys):
  frames, masks = panning_clip(6, height=48, width=80, seed=6)
  out = tmp_path / "out.mp4"
  assert (
    main(
      [
        "remove",
        *frame_folder(tmp_path, frames, masks),
        "--checkpoint",
        prior_checkpoint,
        "--out",
        str(out),
      ]
    )
    == 0
  )
  rows = stage_rows(capsys.readouterr().err)
  assert {"propagate", "refine", "composite"} <= set(rows)
  assert int(cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT)) == 6


def test_prefetch_threads_flag_changes_no_pixel(prior_checkpoint, tmp_path):
  frames, masks = panning_clip(6, height=48, width=80, seed=7)
  outs = []
  for threads in ("0", "2"):
    out = tmp_path / f"out{threads}"
    assert (
      main(
        [
          "remove",
          *frame_folder(tmp_path, frames, masks),
          "--checkpoint",
          prior_checkpoint,
          "--online",
          "--prefetch",
          threads,
          "--backend",
          "jax",  # auto could pick either
          "--out",
          str(out),
        ]
      )
      == 0
    )
    outs.append(np.stack([cv2.imread(str(out / n)) for n in sorted(os.listdir(out))]))
  assert len(outs[0]) == 6
  np.testing.assert_array_equal(outs[0], outs[1])


def test_remove_video_online_to_mp4(checkpoint, tmp_path, capsys):
  frames, masks = clip(9, seed=5)
  write_video(tmp_path / "in.mp4", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8) * 255)
  out = tmp_path / "out.mp4"
  assert (
    main(
      [
        "remove",
        "--video",
        str(tmp_path / "in.mp4"),
        "--masks",
        str(tmp_path / "masks"),
        "--checkpoint",
        checkpoint,
        "--out",
        str(out),
        "--online",
        "--config=configs/tiny.py",
        "--config.model.blocks=1",
      ]
    )
    == 0
  )
  printed = capsys.readouterr().err
  assert "mean" in printed and "p95" in printed
  cap = cv2.VideoCapture(str(out))
  assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 9
  assert [f for f in os.listdir(tmp_path) if "partial" in f] == []


def test_remove_bad_inputs_are_clear_errors(checkpoint, tmp_path, capsys):
  frames, masks = clip(8, seed=6)
  write_images(tmp_path / "frames", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8) * 255)
  write_images(tmp_path / "few", masks[:6].astype(np.uint8) * 255)
  run = ["remove", "--frames", str(tmp_path / "frames"), "--checkpoint", checkpoint]
  assert_input_error(
    capsys,
    "no mask for 2 of 8 frames: 00006, 00007",
    run + ["--masks", str(tmp_path / "few"), "--out", str(tmp_path / "o1")],
  )
  (tmp_path / "bad.mp4").write_bytes(b"not a video")
  assert_input_error(
    capsys,
    "bad.mp4",
    [
      "remove",
      "--video",
      str(tmp_path / "bad.mp4"),
      "--masks",
      str(tmp_path / "masks"),
      "--checkpoint",
      checkpoint,
      "--out",
      str(tmp_path / "o2"),
    ],
  )
  assert_input_error(
    capsys,
    r"does not fit the config[\s\S]*checkpoint \(3, 3, 128, 32\) vs config \(3, 3, 128, 16\)",
    run
    + [
      "--masks",
      str(tmp_path / "masks"),
      "--out",
      str(tmp_path / "o3"),
      "--config=configs/tiny.py",
      "--config.model.channels=16",
      "--config.model.blocks=1",
    ],
  )
  # A corrupt last frame fails after frames 0..3 were written: the partial output is removed.
  (tmp_path / "frames" / "00007.png").write_bytes(b"corrupt")
  assert_input_error(
    capsys, "00007.png", run + ["--masks", str(tmp_path / "masks"), "--out", str(tmp_path / "o4")]
  )
  assert not any(p.startswith("o") for p in os.listdir(tmp_path))  # nothing half-written


def test_video_is_accepted_positionally(tmp_path, capsys):
  frames, masks = clip(5, seed=8)
  write_video(tmp_path / "in.mp4", frames)
  write_images(tmp_path / "masks", masks.astype(np.uint8) * 255)
  out = tmp_path / "out.mp4"
  argv = [str(tmp_path / "in.mp4"), "--masks", str(tmp_path / "masks"), "--out", str(out)]
  assert main(["remove", *argv, "--method", "telea"]) == 0
  assert int(cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT)) == 5
  assert f"wrote 5 frames to {out}" in capsys.readouterr().out
  with pytest.raises(SystemExit) as exit_info:  # one source only
    main(["remove", *argv, "--video", str(tmp_path / "in.mp4")])
  assert exit_info.value.code == 2
  assert "not allowed with argument" in capsys.readouterr().err


def test_a_bad_output_is_refused_before_the_model_loads(tmp_path, capsys, monkeypatch):
  from dgan_jax.removal import command

  def no_model(*args, **kwargs):
    raise AssertionError("the model was loaded before --out was checked")

  monkeypatch.setattr(command, "resolve_model", no_model)
  frames, masks = clip(4, seed=9)
  args = ["remove", *frame_folder(tmp_path, frames, masks)]
  (tmp_path / "full").mkdir()
  (tmp_path / "full" / "x.png").write_bytes(b"")
  assert_input_error(
    capsys, "full: output folder exists and is not empty", args + ["--out", str(tmp_path / "full")]
  )
  assert_input_error(
    capsys, "the folder .*nowhere does not exist", args + ["--out", str(tmp_path / "nowhere/o.mp4")]
  )


def test_cli_methods_are_the_pipelines():
  from dgan_jax.cli import build_parser

  base = ["remove", "--frames", "f", "--masks", "m", "--out", "o"]
  assert build_parser().parse_args(base).method is None  # the command resolves it
  for method in removal.METHODS:
    assert build_parser().parse_args(base + ["--method", method]).method == method
  with pytest.raises(SystemExit):
    build_parser().parse_args(base + ["--method", "sttn"])


def test_the_default_method_is_propagate(tmp_path, capsys):
  """Without --method (and --checkpoint) no network runs: no refine stage, the same frames."""
  frames, masks = clip(4, height=32, width=48, seed=7)
  args = ["remove", *frame_folder(tmp_path, frames, masks)]
  assert main([*args, "--out", str(tmp_path / "default")]) == 0
  assert "refine" not in stage_rows(capsys.readouterr().err)
  assert main([*args, "--out", str(tmp_path / "propagate"), "--method", "propagate"]) == 0
  np.testing.assert_array_equal(
    read_pngs(tmp_path / "default", 4), read_pngs(tmp_path / "propagate", 4)
  )


def test_without_checkpoint_dgan_uses_the_shipped_model(tmp_path, capsys):
  from dgan_jax.removal import default_model

  frames, masks = clip(4, height=32, width=48, seed=7)
  args = ["remove", *frame_folder(tmp_path, frames, masks), "--out", str(tmp_path / "out")]
  args += ["--method", "dgan"]
  if not os.path.exists(default_model.ASSET):  # not built yet (`make train-default`)
    assert_input_error(capsys, "shipped model is missing", args)
    assert not os.path.exists(tmp_path / "out")
    return
  assert main(args) == 0
  dil = cross_dilate(masks, default_model.load_default_model()[0].inference.dilate)
  np.testing.assert_array_equal(read_pngs(tmp_path / "out", 4)[~dil], frames[~dil])
  assert "refine" in stage_rows(capsys.readouterr().err)


def test_fused_masks_remove_what_dgan_segment_fused_marks(tmp_path):
  """`--masks fused` online equals removing with the masks `dgan segment --method fused` wrote
  (a video file: both count the fusion's seconds in its frame rate)."""
  from dgan_jax.data.synthetic import render_video
  from dgan_jax.segmentation import SegmentationError, models

  try:
    models.model_path(models.SELFIE)
  except SegmentationError as e:
    pytest.skip(f"person model not fetched ({e})")
  rng = np.random.default_rng(np.random.SeedSequence([11, 22]))
  video = render_video(rng, 12, 96, 96, close_up=False)
  clip = str(tmp_path / "clip.avi")
  write_video(clip, video.frames, fps=10)
  seg = ["segment", "--video", clip, "--method", "fused", "--out", str(tmp_path / "masks")]
  assert main(seg + ["--no-preview"]) == 0
  common = ["--video", clip, "--method", "propagate", "--online", "--dilate", "0"]
  assert main(["remove", *common, "--masks", "fused", "--out", str(tmp_path / "a")]) == 0
  given = ["--masks", str(tmp_path / "masks"), "--out", str(tmp_path / "b")]
  assert main(["remove", *common, *given]) == 0
  a, b = read_pngs(tmp_path / "a", 12), read_pngs(tmp_path / "b", 12)
  np.testing.assert_array_equal(a, b)
  from dgan_jax.data.readers import VideoFile

  decoded = VideoFile(clip)
  assert (a != np.stack([decoded.frame(i) for i in range(12)])).any()  # something was removed


@pytest.mark.parametrize("online", [False, True])
def test_automatic_masks_remove_a_walker(tmp_path, online):
  """`--masks motion`: the segmenter finds the walker, the output differs only around it."""
  from dgan_jax.data.synthetic import render_video

  masks = "motion"

  rng = np.random.default_rng(np.random.SeedSequence([11, 22]))
  video = render_video(rng, 24, 96, 96, close_up=False)
  write_images(tmp_path / "frames", video.frames)
  out = tmp_path / "out"
  args = [
    "remove",
    "--frames",
    str(tmp_path / "frames"),
    "--masks",
    masks,
    "--method",
    "propagate",
    "--out",
    str(out),
    "--dilate",
    "0",
  ] + (["--online"] if online else [])
  assert main(args) == 0
  result = read_pngs(out, len(video.frames))
  changed = np.any(result != video.frames, axis=-1)
  walker = video.ids > 0
  grown = np.stack([cv2.dilate(w.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0 for w in walker])
  assert changed[8:].sum() > 0.3 * walker[8:].sum()  # after the segmenter's warm-up
  assert (changed & ~grown).sum() < 0.03 * changed.size  # little far from the walker
  # The removal brings the frames closer to the clean background.

  def err(x):
    return np.abs(x[8:].astype(float) - video.clean[8:]).mean()

  assert err(result) < err(video.frames)


def test_checkpoint_whose_prior_setting_differs_from_the_config_is_named(
  checkpoint, tmp_path, capsys
):
  """A prior='none' checkpoint asked to run as a prior model: one line naming the layer."""
  from dgan_jax.checkpoints import CheckpointError

  with pytest.raises(
    CheckpointError, match=r"encoder.*conv_0.*kernel.*\(3, 3, 4, \d+\) vs config \(3, 3, 8"
  ):
    removal.resolve_model(
      "dgan",
      checkpoint,
      ["--config=configs/tiny.py", "--config.model.blocks=1", "--config.model.prior=propagation"],
      None,
      None,
    )
  args = frame_folder(tmp_path, *clip(2, 64, 64)) + [
    "--checkpoint",
    checkpoint,
    "--out",
    str(tmp_path / "o"),
    "--config=configs/tiny.py",
    "--config.model.blocks=1",
    "--config.model.prior=propagation",
  ]
  assert_input_error(capsys, r"does not fit the config", ["remove"] + args)
  assert not os.path.exists(tmp_path / "o")
