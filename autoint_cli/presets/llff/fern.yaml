# llff/paper on fern under the run name llff_fern (the same as `autoint train llff/paper
# --data datasets/nerf_llff_data/fern --set name=llff_fern`).
base: llff/paper
name: llff_fern
data:
  path: datasets/nerf_llff_data/fern
