# AutoInt on the built-in procedural scene, sized for a 2-core CPU (what `autoint demo` runs).
name: builtin
data:
  path: builtin
  builtin_size: 48
  builtin_views: 24
field:
  n_sections: 16
  samples_per_section: 2
  width: 64
  layers: 4
  shared_trunk: true
  position_bands: 6
  orientation_bands: 0  # the built-in scene is Lambertian; few views overfit a view input
  sampler:  # the paper's sampling network, smaller
    kind: paper
    width: 64
    layers: 3
train:
  steps: 1500
  rays_per_step: 1024
  lr: 3.0e-3
  val_every: 500
  ckpt_every: 500
  log_every: 100
