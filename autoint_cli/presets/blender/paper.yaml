# AutoInt on a NeRF-synthetic scene with the paper's settings (GPU scale: 800×800, 10×256 Swish
# integral networks, N = 32 sections, 4 samples per section, 4096 rays per step). The scene:
# --data datasets/nerf_synthetic/<scene> (default lego; `autoint download blender` puts the
# eight scenes there).
name: blender_paper
data:
  path: datasets/nerf_synthetic/lego  # relative to the working directory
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
  sampler:
    kind: paper  # the paper's sampling network
train:
  steps: 300000
  rays_per_step: 4096
  chunk: 1024
  lr: 5.0e-4
  lr_decay_gamma: 0.2  # the paper's StepLR ×0.2 after 200k iterations, as a smooth decay
  lr_decay_steps: 200000
  fused_kernels: true
  val_every: 5000
  ckpt_every: 5000
render:
  chunk: 16384
