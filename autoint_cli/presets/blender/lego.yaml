# blender/paper on lego under the run name blender_lego (the same as `autoint train blender/paper
# --data datasets/nerf_synthetic/lego --set name=blender_lego`).
base: blender/paper
name: blender_lego
data:
  path: datasets/nerf_synthetic/lego
