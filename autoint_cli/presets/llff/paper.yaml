# AutoInt on an LLFF forward-facing scene with the paper's settings (GPU scale: 504×378 in NDC,
# 10×256 Swish integral networks, N = 32 sections, 1024 rays per step): blender/paper's networks
# and schedule with the LLFF data section. The scene: --data datasets/nerf_llff_data/<scene>
# (default fern; `autoint download llff` puts the eight scenes there).
base: blender/paper
name: llff_paper
data:
  path: datasets/nerf_llff_data/fern  # relative to the working directory
  format: llff
  factor: 8
  background: black
train:
  rays_per_step: 1024
  chunk: 512
nerf:
  raw_noise_std: 1.0  # NeRF's LLFF setting (its Blender setting, 0, comes from blender/paper)
