# Former name of blender/cpu.
base: blender/cpu
