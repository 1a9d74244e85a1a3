"""The DBoW2 text vocabulary: format as ORB-SLAM3's loader reads it, and TF-IDF weights that
match a descent of the training descriptors through the written tree (DBoW2's `transform`)."""

import numpy as np
import pytest
import skimage.data

from dgan_jax.eval import orb, vocab


def _images():
  import cv2

  return [
    cv2.cvtColor(getattr(skimage.data, n)(), cv2.COLOR_RGB2GRAY)
    for n in ("astronaut", "coffee", "chelsea")
  ]


def parse(path):
  with open(path) as f:
    text = f.read()
  assert not text.endswith("\n")  # the loader would read a trailing newline as an empty node
  lines = text.split("\n")
  header = [int(v) for v in lines[0].split()]
  nodes = [{"parent": -1, "children": []}]
  for line in lines[1:]:
    fields = line.split()
    assert len(fields) == 2 + 32 + 1
    parent, leaf = int(fields[0]), int(fields[1])
    assert parent < len(nodes)  # parents come first
    nodes.append(
      {
        "parent": parent,
        "leaf": leaf,
        "children": [],
        "desc": np.array([int(b) for b in fields[2:34]], np.uint8),
        "weight": float(fields[34]),
      }
    )
    nodes[parent]["children"].append(len(nodes) - 1)
  return header, nodes


def descend(nodes, descriptor):
  bits = np.unpackbits(descriptor)
  node = 0
  while nodes[node]["children"]:
    children = nodes[node]["children"]
    distances = [np.count_nonzero(np.unpackbits(nodes[c]["desc"]) != bits) for c in children]
    node = children[int(np.argmin(distances))]
  return node


def test_vocabulary_format_and_idf(tmp_path):
  out = str(tmp_path / "voc.txt")
  images = _images()
  stats = vocab.build_vocabulary(images, out, k=5, levels=3, features_per_image=150)
  header, nodes = parse(out)
  assert header == [5, 3, 0, 0]
  assert stats["nodes"] == len(nodes)
  for node in nodes[1:]:
    assert bool(node["leaf"]) == (not node["children"])  # words are exactly the leaves
    assert len(node["children"]) <= 5
    if not node["leaf"]:
      assert node["weight"] == 0.0
  per_image = [orb.descriptors(image, 150) for image in images]
  seen = {}
  for index, descriptors in enumerate(per_image):
    for d in descriptors:
      seen.setdefault(descend(nodes, d), set()).add(index)
  for word, images_with in seen.items():
    assert nodes[word]["weight"] == pytest.approx(np.log(3 / len(images_with)), abs=1e-5)
  assert set(seen) == {i for i, n in enumerate(nodes[1:], 1) if n["leaf"]}


def test_bad_parameters_and_blank_images(tmp_path):
  with pytest.raises(ValueError, match="k="):
    vocab.build_vocabulary(_images(), str(tmp_path / "v.txt"), k=30)
  with pytest.raises(ValueError, match="no ORB descriptors"):
    vocab.build_vocabulary([np.zeros((64, 64), np.uint8)], str(tmp_path / "v.txt"))
  with pytest.raises(ValueError, match="no .png"):
    vocab.folder_images(str(tmp_path))
