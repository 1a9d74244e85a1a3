"""`dgan vocab`: a DBoW2 text-format ORB vocabulary built from the project's own images.

ORB-SLAM3 needs a bag-of-words vocabulary; the standard ORBvoc.txt cannot be downloaded here, so
this builds one the same way DBoW2 does: hierarchical k-means (k-medians in Hamming space with
k-means++ seeding and bitwise majority centroids) over 256-bit ORB descriptors, k branches, L
levels, and TF-IDF leaf weights idf = log(N images / images containing the word).

Text format, as DBoW2's `TemplatedVocabulary::loadFromTextFile` in ORB-SLAM3 reads it: a header
`k L scoring weighting` (scoring 0 = L1 norm, weighting 0 = TF-IDF), then one line per node but
the root, parents before children: `parent_id is_leaf b0 b1 ... b31 weight` with the descriptor
as 32 decimal bytes. Node ids are the line order (root = 0). The last line has no newline: the
loader reads until EOF and would add an empty node for a trailing one.
"""

from __future__ import annotations

import collections
import glob
import os

import cv2
import numpy as np
from tqdm import tqdm

from dgan_jax.errors import InputError
from dgan_jax.eval import orb

DESCRIPTOR_BYTES = 32
SCORING_L1 = 0
WEIGHTING_TF_IDF = 0
DEFAULT_PHOTOS = (
  "astronaut",
  "chelsea",
  "coffee",
  "rocket",
  "brick",
  "grass",
  "gravel",
  "camera",
  "coins",
  "immunohistochemistry",
  "hubble_deep_field",
  "moon",
  "clock",
  "page",
)


def builtin_images() -> list[np.ndarray]:
  """Grey photographs from skimage.data at three scales and two rotations (more descriptors)."""
  import skimage.data

  images = []
  for name in DEFAULT_PHOTOS:
    image = getattr(skimage.data, name)()
    grey = cv2.cvtColor(image[..., :3], cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    for scale in (0.7, 1.0, 1.4):
      scaled = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
      images.append(scaled)
      images.append(cv2.rotate(scaled, cv2.ROTATE_90_CLOCKWISE))
  return images


def folder_images(folder: str) -> list[np.ndarray]:
  """Grey images of a folder (png/jpg, recursive); ValueError naming the folder if none."""
  paths = sorted(
    p
    for ext in ("png", "jpg", "jpeg")
    for p in glob.glob(os.path.join(folder, "**", f"*.{ext}"), recursive=True)
  )
  if not paths:
    raise InputError(f"{folder}: no .png/.jpg images for the vocabulary")
  images = []
  for path in paths:
    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
      raise InputError(f"{path}: not a readable image")
    images.append(image)
  return images


def unpack_bits(descriptors: np.ndarray) -> np.ndarray:
  """(N, 32) uint8 -> (N, 256) float32 of 0/1 (bit order irrelevant: packed back the same way)."""
  return np.unpackbits(descriptors, axis=1).astype(np.float32)


def hamming_to(bits: np.ndarray, centers: np.ndarray) -> np.ndarray:
  """(N, K) Hamming distances as |a| + |b| - 2 a.b (one matrix product)."""
  return bits.sum(1, keepdims=True) + centers.sum(1)[None, :] - 2.0 * bits @ centers.T


def kmeans_hamming(
  bits: np.ndarray, k: int, rng: np.random.Generator, iterations: int = 10
) -> tuple[np.ndarray, np.ndarray]:
  """k-medians of binary vectors: k-means++ seeds, assignment by Hamming, majority centres.

  Returns:
    (centres (K, 256) of 0/1, labels (N,)); K = min(k, number of distinct vectors).
  """
  centers = [bits[rng.integers(len(bits))]]
  nearest = hamming_to(bits, np.stack(centers))[:, 0]
  while len(centers) < k and nearest.max() > 0:
    probs = nearest**2 / np.sum(nearest**2)
    centers.append(bits[rng.choice(len(bits), p=probs)])
    nearest = np.minimum(nearest, hamming_to(bits, centers[-1][None])[:, 0])
  centers = np.stack(centers)
  labels = np.argmin(hamming_to(bits, centers), axis=1)
  for _ in range(iterations):
    for j in range(len(centers)):
      members = bits[labels == j]
      if len(members):
        centers[j] = (members.mean(0) > 0.5).astype(np.float32)
    new_labels = np.argmin(hamming_to(bits, centers), axis=1)
    if np.array_equal(new_labels, labels):
      break
    labels = new_labels
  keep = [j for j in range(len(centers)) if np.any(labels == j)]
  remap = {j: i for i, j in enumerate(keep)}
  return centers[keep], np.array([remap[j] for j in labels])


def build_tree(bits: np.ndarray, k: int, levels: int, seed: int) -> list[dict]:
  """Hierarchical k-means; nodes in breadth-first order, node 0 the root.

  Each node: {'parent', 'center' (256 bits), 'members' (indices), 'leaf'}. A cluster of at most k
  descriptors splits into one child per distinct descriptor; single-descriptor or level-L nodes
  are leaves. Every descriptor is a member of the child nearest to it (first on ties), so the
  membership is what DBoW2's descent (`transform`) gives and the idf weights match it.
  """
  rng = np.random.default_rng(seed)
  nodes = [
    {"parent": -1, "center": None, "members": np.arange(len(bits)), "level": 0, "leaf": False}
  ]
  queue = collections.deque([0])
  while queue:
    nid = queue.popleft()
    node = nodes[nid]
    members = node["members"]
    if node["level"] >= levels or len(members) <= 1:
      node["leaf"] = True
      continue
    if len(members) <= k:  # one child per distinct descriptor, members to the nearest (first)
      centers = np.unique(bits[members], axis=0)
      labels = np.argmin(hamming_to(bits[members], centers), axis=1)
    else:
      centers, labels = kmeans_hamming(bits[members], k, rng)
    if len(centers) == 1 and nid != 0:  # identical descriptors: nothing to split
      node["leaf"] = True
      continue
    for j, center in enumerate(centers):
      nodes.append(
        {
          "parent": nid,
          "center": center,
          "members": members[labels == j],
          "level": node["level"] + 1,
          "leaf": False,
        }
      )
      queue.append(len(nodes) - 1)
  return nodes


def idf_weights(nodes: list[dict], image_of: np.ndarray, num_images: int) -> dict[int, float]:
  """idf per leaf: log(N images / images with a descriptor in the leaf)."""
  return {
    i: float(np.log(num_images / len(np.unique(image_of[n["members"]]))))
    for i, n in enumerate(nodes)
    if n["leaf"] and i != 0
  }


def vocabulary_text(nodes: list[dict], weights: dict[int, float], k: int, levels: int) -> str:
  lines = [f"{k} {levels} {SCORING_L1} {WEIGHTING_TF_IDF}"]
  for i, node in enumerate(nodes[1:], 1):
    packed = np.packbits(node["center"].astype(np.uint8))
    lines.append(
      f"{node['parent']} {int(node['leaf'])} "
      + " ".join(str(int(b)) for b in packed)
      + f" {weights.get(i, 0.0):.6f}"
    )
  return "\n".join(lines)


def build_vocabulary(
  images: list[np.ndarray],
  out: str,
  *,
  k: int = 10,
  levels: int = 5,
  seed: int = 0,
  features_per_image: int = 1500,
) -> dict:
  """Extracts ORB descriptors of `images`, builds the tree and writes `out` atomically.

  Returns:
    {'images', 'descriptors', 'nodes', 'words'}.
  """
  if not 2 <= k <= 20 or not 1 <= levels <= 10:
    raise InputError(f"DBoW2 needs 2 <= k <= 20 and 1 <= L <= 10, got k={k}, L={levels}")
  per_image = [
    orb.descriptors(image, features_per_image)
    for image in tqdm(images, desc="ORB descriptors", unit="image")
  ]
  per_image = [d for d in per_image if d is not None and len(d)]
  if not per_image:
    raise InputError("no ORB descriptors in the vocabulary images (all blank?)")
  descriptors = np.concatenate(per_image)
  image_of = np.concatenate([np.full(len(d), i) for i, d in enumerate(per_image)])
  nodes = build_tree(unpack_bits(descriptors), k, levels, seed)
  text = vocabulary_text(nodes, idf_weights(nodes, image_of, len(per_image)), k, levels)
  tmp = out + ".tmp"
  with open(tmp, "w") as f:
    f.write(text)
  os.replace(tmp, out)
  return {
    "images": len(per_image),
    "descriptors": len(descriptors),
    "nodes": len(nodes),
    "words": sum(n["leaf"] for n in nodes[1:]),
  }


def build_vocabulary_cli(args) -> None:
  """`dgan vocab --out FILE [--images DIR] [--seed S]`."""
  images = folder_images(args.images) if args.images else builtin_images()
  stats = build_vocabulary(images, args.out, seed=args.seed)
  print(
    f"wrote {args.out}: {stats['words']} words, {stats['nodes']} nodes from "
    f"{stats['descriptors']} descriptors of {stats['images']} images"
  )
