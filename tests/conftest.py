"""Suite-wide settings."""

import torch

# The tests run many tiny tensor ops; on a 2-core machine a second intra-op thread
# only adds synchronisation (measured: 25-configuration VI 0.8 s with 2 threads,
# 0.016 s with 1, under load). Benchmarks and training scripts keep torch's default.
torch.set_num_threads(1)
