# AutoInt and the NeRF baseline on any NeRF-synthetic scene at 100×100 (factor 8), sized for a
# 2-core CPU (screened on lego). `autoint compare` trains AutoInt N=8/16/32
# (--set field.n_sections=N) and NeRF (--set model=nerf, the `nerf:` section) each for the same
# budget (train.max_minutes of train.clock); only data.path changes between scenes
# (--data datasets/nerf_synthetic/<scene>, default lego). Rays are clipped to the box carved
# from the training masks.
name: blender_cpu
data:
  path: datasets/nerf_synthetic/lego  # relative to the working directory
  format: blender
  factor: 8
  background: white
  aabb: estimate  # carved from the training alpha: misses get the background at no cost
field:
  n_sections: 32
  samples_per_section: 1  # K=1: twice the steps of K=2 in the same wall-clock, same PSNR per step
  width: 128
  layers: 6
  activation: swish
  shared_trunk: true  # one 4-output network: half the cost of separate σ and colour nets
  position_bands: 10
  orientation_bands: 4
  sampler:  # the paper's sampling network, smaller
    kind: paper
    width: 64
    layers: 3
nerf:  # the NeRF baseline at the same width and depth (64 coarse + 128 fine samples)
  width: 128
  layers: 6
  skip: 3  # PE(x) joins the output of layer 3 of 6 (NeRF: skips=[4] of 8)
  position_bands: 10
  direction_bands: 4
  samples: 64  # coarse points
  sampler:  # NeRF's own: coarse points, then fine importance samples
    kind: coarse-fine
    fine: 128
train:
  steps: 1000000  # the time budget ends training
  max_minutes: 30
  clock: cpu  # the process's own CPU time: fair between methods on a shared machine
  fused_kernels: true  # compiled jet kernels: 1.4× the CPU training speed (eager if compiling fails)
  rays_per_step: 1024
  chunk: 1024
  lr: 3.0e-3  # better than 1e-3 for both AutoInt and NeRF in short CPU budgets
  lr_decay_gamma: 0.1
  lr_decay_steps: 20000
  threads: 1  # 1 thread per process: fastest per core for these small networks
  val_every: 0
  ckpt_every: 250
  log_every: 50
render:
  chunk: 4096
  early_stop: 1.0e-4
