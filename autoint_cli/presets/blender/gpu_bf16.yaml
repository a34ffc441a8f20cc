# GPU preset: blender/paper's settings (networks, N, K, 4096 rays per step, lr schedule) with
# bf16 autocast (GPUs with bf16: Ampere or newer, e.g. A100, H100, RTX 30xx), all rays of a step
# in one pass (chunk 4096; about 14 GiB peak, estimated from the per-ray memory measured on CPU,
# against about 24 GiB in fp32). Φ at the posts (the integral render) stays fp32 with TF32 off.
# Any Blender scene: --data datasets/nerf_synthetic/<scene> (default lego).
base: blender/paper
name: blender_gpu_bf16
train:
  chunk: 4096
  precision: bf16
