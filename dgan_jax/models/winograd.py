"""3x3 stride-1 convolutions by Winograd's minimal filtering F(4x4, 3x3) (Lavin & Gray, 2016).

Each 6x6 input tile d (stride 4) and the kernel g are transformed, V = B^T d B and U = G g G^T;
the 36 tile positions are then 36 independent (tiles x in) @ (in x out) matmuls, and
Y = A^T M A gives a 4x4 output tile: 36 multiplies per 16 outputs instead of 144, and the tiles
take 2.25x the input's memory (F(2x2, 3x3) would take 4x for a 2.25x saving). XLA:CPU runs the
matmuls well and its direct 3x3 convolution (and more so that conv's weight gradient) less so.

`conv3x3_winograd` is the same function as `jax.lax.conv_general_dilated` with padding equal to
the dilation, up to float32 rounding (about 1e-5 of the output's scale instead of 1e-6: the
transforms hold constants up to 8). Its gradient is written out (`custom_vjp`): the transposed
output transform, two batched matmuls and the transposed input and kernel transforms, with the
tiles recomputed from x, so the backward pass keeps what a direct convolution keeps (x).
Dilation d is d * d interleaved convolutions on the phase sub-grids; sizes that the tiles do not
divide are zero-padded at the bottom / right and cropped (exact: the convolution pads with zeros).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

TILE = 4  # output tile side m of F(m x m, 3 x 3)
SPAN = TILE + 2  # input tile side
# B^T (6x6), G (6x3), A^T (4x6) for the interpolation points 0, +-1, +-2 and infinity.
INPUT_MATRIX = np.array(
  [
    [4, 0, -5, 0, 1, 0],
    [0, -4, -4, 1, 1, 0],
    [0, 4, -4, -1, 1, 0],
    [0, -2, -1, 2, 1, 0],
    [0, 2, -1, -2, 1, 0],
    [0, 4, 0, -5, 0, 1],
  ],
  np.float64,
)
KERNEL_MATRIX = np.array(
  [
    [1 / 4, 0, 0],
    [-1 / 6, -1 / 6, -1 / 6],
    [-1 / 6, 1 / 6, -1 / 6],
    [1 / 24, 1 / 12, 1 / 6],
    [1 / 24, -1 / 12, 1 / 6],
    [0, 0, 1],
  ],
  np.float64,
)
OUTPUT_MATRIX = np.array(
  [[1, 1, 1, 1, 1, 0], [0, 1, -1, 2, -2, 0], [0, 1, 1, 4, 4, 0], [0, 1, -1, 8, -8, 1]], np.float64
)


def _combine(matrix: np.ndarray, terms: list) -> list:
  """[sum_j matrix[i, j] * terms[j] for each row i] as adds and constant scalings (zeros skipped),
  which XLA fuses into one elementwise loop per transform."""
  out = []
  for row in matrix:
    acc = None
    for coef, term in zip(row, terms):
      if coef == 0:
        continue
      scaled = term if coef == 1 else -term if coef == -1 else term * float(coef)
      acc = scaled if acc is None else acc + scaled
    out.append(acc)
  return out


def _tile_counts(h: int, w: int, d: int) -> tuple[int, int]:
  return h // d // TILE, w // d // TILE


def input_tiles(x: jax.Array, d: int) -> jax.Array:
  """x (n, h, w, c) with h, w multiples of TILE * d -> V (36, tiles, c).

  Phase (p, q) of dilation d is the sub-grid x[:, p::d, q::d]; the phases ride along as axes.
  """
  n, h, w, c = x.shape
  th, tw = _tile_counts(h, w, d)
  xv = x.reshape(n, h // d, d, w // d, d, c)
  # One zero row / column before (the conv's padding), enough after for whole TILE blocks.
  pad_h, pad_w = TILE * (th + 1) - h // d - 1, TILE * (tw + 1) - w // d - 1
  xv = jnp.pad(xv, ((0, 0), (1, pad_h), (0, 0), (1, pad_w), (0, 0), (0, 0)))
  blocks = xv.reshape(n, th + 1, TILE, d, tw + 1, TILE, d, c)
  # Tile row t of every tile i is padded row TILE * i + t: block i + t // TILE, offset t % TILE.
  rows = [blocks[:, t // TILE : t // TILE + th, t % TILE] for t in range(SPAN)]
  rows = jnp.stack(_combine(INPUT_MATRIX, rows))  # (6, n, th, d, tw + 1, TILE, d, c)
  cols = [rows[:, :, :, :, t // TILE : t // TILE + tw, t % TILE] for t in range(SPAN)]
  tiles = jnp.stack(_combine(INPUT_MATRIX, cols), axis=1)  # (6, 6, n, th, d, tw, d, c)
  return tiles.reshape(SPAN * SPAN, -1, c)


def kernel_tiles(kernel: jax.Array) -> jax.Array:
  """(3, 3, in, out) -> U (36, in, out): G g G^T as one (36 x 9) matmul."""
  transform = jnp.asarray(np.kron(KERNEL_MATRIX, KERNEL_MATRIX), kernel.dtype)
  return jnp.dot(transform, kernel.reshape(9, -1)).reshape(SPAN * SPAN, *kernel.shape[2:])


def output_from_tiles(m: jax.Array, shape: tuple[int, ...], d: int) -> jax.Array:
  """M (36, tiles, out) -> y (n, h, w, out): A^T M A of every tile, tiles and phases interleaved."""
  n, h, w, co = shape
  th, tw = _tile_counts(h, w, d)
  m = m.reshape(SPAN, SPAN, n, th, d, tw, d, co)
  rows = _combine(OUTPUT_MATRIX, [m[i] for i in range(SPAN)])  # TILE x (6, n, th, d, tw, d, co)
  y = jnp.stack(
    [jnp.stack(_combine(OUTPUT_MATRIX, [r[j] for j in range(SPAN)]), axis=4) for r in rows], axis=2
  )  # (n, th, TILE, d, tw, TILE, d, co)
  return y.reshape(n, h, w, co)


def output_tiles_transposed(dy: jax.Array, d: int) -> jax.Array:
  """The transpose of `output_from_tiles`: dy (n, h, w, out) -> dM (36, tiles, out)."""
  n, h, w, co = dy.shape
  th, tw = _tile_counts(h, w, d)
  t = dy.reshape(n, th, TILE, d, tw, TILE, d, co)
  rows = _combine(
    OUTPUT_MATRIX.T, [t[:, :, i] for i in range(TILE)]
  )  # 6 x (n, th, d, tw, TILE, d, co)
  dm = jnp.stack(
    [jnp.stack(_combine(OUTPUT_MATRIX.T, [r[:, :, :, :, j] for j in range(TILE)])) for r in rows]
  )
  return dm.reshape(SPAN * SPAN, -1, co)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def _conv_tiled(x: jax.Array, kernel: jax.Array, d: int) -> jax.Array:
  m = jnp.einsum("kpc,kco->kpo", input_tiles(x, d), kernel_tiles(kernel))
  return output_from_tiles(m, (*x.shape[:3], kernel.shape[-1]), d)


def _conv_tiled_fwd(x, kernel, d):
  return _conv_tiled(x, kernel, d), (x, kernel)


def _conv_tiled_bwd(d, residuals, dy):
  x, kernel = residuals
  v, input_tiles_t = jax.vjp(lambda x_: input_tiles(x_, d), x)
  u, kernel_tiles_t = jax.vjp(kernel_tiles, kernel)
  dm = output_tiles_transposed(dy, d)
  dv = jnp.einsum("kpo,kco->kpc", dm, u)
  du = jnp.einsum("kpc,kpo->kco", v, dm)
  return input_tiles_t(dv)[0], kernel_tiles_t(du)[0]


_conv_tiled.defvjp(_conv_tiled_fwd, _conv_tiled_bwd)


def conv3x3_winograd(x: jax.Array, kernel: jax.Array, dilation: int = 1) -> jax.Array:
  """NHWC x HWIO 3x3 cross-correlation, stride 1, zero padding `dilation` on every side.

  Args:
    x: (n, h, w, in).
    kernel: (3, 3, in, out).
    dilation: kernel dilation (the padding equals it, so the output is (n, h, w, out)).
  """
  if kernel.shape[:2] != (3, 3):
    raise ValueError(f"conv3x3_winograd takes a 3x3 kernel, got {tuple(kernel.shape)}")
  n, h, w, _ = x.shape
  step = TILE * dilation
  pad_h, pad_w = -h % step, -w % step
  if pad_h or pad_w:
    x = jnp.pad(x, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)))
  y = _conv_tiled(x, kernel, dilation)
  return y[:, :h, :w] if pad_h or pad_w else y
