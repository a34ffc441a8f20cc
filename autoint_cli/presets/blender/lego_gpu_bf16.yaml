# Former name of blender/gpu_bf16.
base: blender/gpu_bf16
