# GPU preset: configs/blender/lego.yaml's paper settings (networks, N, K, 4096 rays per step,
# lr schedule) with bf16 autocast (GPUs with bf16: Ampere or newer, e.g. A100, H100, RTX 30xx),
# all rays of a step in one pass (chunk 4096; about 14 GiB peak, estimated from the per-ray memory
# measured on CPU, against about 24 GiB in fp32). Φ at the posts (the integral render) stays fp32
# with TF32 off. Any Blender scene: --set data.path=/path/to/nerf_synthetic/<scene> --set name=...
name: blender_lego_gpu_bf16
data:
  path: data/nerf_synthetic/lego
  format: blender
  factor: 1
  background: white  # NeRF convention (the official AutoInt code trains on black)
field:
  n_sections: 32
  samples_per_section: 4
  width: 256
  layers: 10
  activation: swish
  shared_trunk: false
  use_sampler: true
train:
  steps: 300000
  rays_per_step: 4096
  chunk: 4096
  precision: bf16
  lr: 5.0e-4
  lr_decay_gamma: 0.2  # the paper's StepLR ×0.2 after 200k iterations, as a smooth decay
  lr_decay_steps: 200000
  fused_kernels: true
  val_every: 5000
  ckpt_every: 5000
render:
  chunk: 16384
