import torch

# The test networks are tiny: one thread avoids OpenMP overhead and contention on shared CPUs.
torch.set_num_threads(1)
