# GPU preset: blender/paper's settings (networks, N, K, 4096 rays per step, lr schedule) with
# fp16 autocast and loss scaling (GradScaler), for GPUs without bf16 (V100, T4, RTX 20xx), all
# rays of a step in one pass (chunk 4096; about 14 GiB peak, estimated from the per-ray memory
# measured on CPU, against about 24 GiB in fp32). Φ at the posts (the integral render) stays
# fp32 with TF32 off. Any Blender scene: --data datasets/nerf_synthetic/<scene> (default lego).
base: blender/paper
name: blender_gpu_fp16
train:
  chunk: 4096
  precision: fp16
