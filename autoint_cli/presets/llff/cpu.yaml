# AutoInt and the NeRF baseline on any LLFF forward-facing scene at 1/24 of the photos
# (fern: 168×126) in NDC, sized for a 2-core CPU (screened on fern, see docs/results.md,
# "AutoInt against NeRF at equal CPU time"):
# blender/cpu's networks, schedule and budget with the LLFF data section, NeRF's LLFF noise and
# 512 rays per step. `autoint compare` trains AutoInt N=8/16/32 (--set field.n_sections=N) and
# NeRF (--set model=nerf, the `nerf:` section) each for the same budget (train.max_minutes of
# train.clock); only data.path changes between scenes (--data datasets/nerf_llff_data/<scene>,
# default fern).
base: blender/cpu
name: llff_cpu
data:
  path: datasets/nerf_llff_data/fern  # relative to the working directory
  format: llff
  factor: 24  # 168×126 (from images/, or images_8/ ÷ 3); 32 does not divide 378 (fern's height)
  background: black
  aabb: null  # NDC rays: no box (blender/cpu carves one from the training masks)
nerf:
  raw_noise_std: 1.0  # NeRF's LLFF setting
train:
  rays_per_step: 512  # screened: 512 beat 1024 at equal CPU time (twice the steps)
  chunk: 512
