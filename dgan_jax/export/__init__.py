"""Moving weights between dgan_jax and the PyTorch / ONNX world.

- `sttn_layout`: Flax <-> the STTN release's state_dict keys and layouts (numpy only).
- `torch_model`: the PyTorch generator and T-PatchGAN in the release's layout (needs torch).
- `sttn_import`: `dgan import-sttn` (release .pth -> dgan checkpoint).
- `exporters`, `onnx_export`: `dgan export --to torch|safetensors|onnx`.
torch, onnx and safetensors come with the `export` extra and are imported by these modules only.
"""
