# AutoInt and the NeRF baseline on any LLFF forward-facing scene at 1/24 of the photos
# (fern: 168×126) in NDC, sized for a 2-core CPU (screened on fern, see README "Results (CPU)").
# scripts/compare.py trains AutoInt N=8/16/32 (--set field.n_sections=N) and NeRF
# (--set model=nerf, the `nerf:` section) each for the same budget (train.max_minutes of
# train.clock); only data.path changes between scenes.
name: llff_cpu
data:
  path: ../shared/data/nerf_llff_data/fern  # relative to the repository root
  format: llff
  factor: 24  # 168×126 (from images/, or images_8/ ÷ 3); 32 does not divide 378 (fern's height)
  background: black
field:
  n_sections: 32
  samples_per_section: 1
  width: 128
  layers: 6
  activation: swish
  shared_trunk: true
  position_bands: 10
  orientation_bands: 4
  use_sampler: true
  sampler_width: 64
  sampler_layers: 3
nerf:  # the NeRF baseline at the same width and depth (64 coarse + 128 fine samples)
  width: 128
  layers: 6
  skip: 3
  position_bands: 10
  direction_bands: 4
  coarse_samples: 64
  fine_samples: 128
  raw_noise_std: 1.0  # NeRF's LLFF setting
train:
  steps: 1000000  # the time budget ends training
  max_minutes: 30
  clock: cpu  # the process's own CPU time: fair between methods on a shared machine
  fused_kernels: true  # compiled jet kernels: 1.4× the CPU training speed (eager if compiling fails)
  rays_per_step: 512  # screened: 512 beat 1024 at equal CPU time (twice the steps)
  chunk: 512
  lr: 3.0e-3
  lr_decay_gamma: 0.1
  lr_decay_steps: 20000
  threads: 1
  val_every: 0
  ckpt_every: 250
  log_every: 50
render:
  chunk: 4096
  early_stop: 1.0e-4
