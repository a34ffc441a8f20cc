# blender/cpu's methods sized for the built-in procedural scene (`autoint compare builtin`): small
# and Lambertian, so tiny networks without a view input, the box from the scene, full resolution.
# The scene itself comes with --set data.path=builtin (as every scene does in autoint compare).
base: blender/cpu
name: builtin_cpu
data:
  aabb: scene
  factor: 1
field:
  width: 64
  layers: 4
  position_bands: 6
  orientation_bands: 0
  sampler:
    kind: paper
    width: 64
    layers: 3
nerf:
  width: 64
  layers: 4
  skip: 2
  position_bands: 6
  direction_bands: -1  # no view input
train:
  lr: 3.0e-3
