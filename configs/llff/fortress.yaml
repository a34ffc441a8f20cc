# AutoInt on the LLFF "fortress" scene with the paper's settings (GPU scale: 504×378 in NDC,
# 10×256 Swish integral networks, N = 32 sections, 1024 rays per step).
# Override the dataset location with: --set data.path=/path/to/nerf_llff_data/fortress
name: llff_fortress
data:
  path: data/nerf_llff_data/fortress
  format: llff
  factor: 8
  background: black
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
  rays_per_step: 1024
  chunk: 512
  lr: 5.0e-4
  lr_decay_gamma: 0.2
  lr_decay_steps: 200000
  fused_kernels: true
  val_every: 5000
  ckpt_every: 5000
render:
  chunk: 16384
