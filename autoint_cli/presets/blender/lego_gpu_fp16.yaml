# Former name of blender/gpu_fp16.
base: blender/gpu_fp16
