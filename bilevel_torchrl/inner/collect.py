"""What the SAC learner collects with and into: its TorchRL collector over the training env
and its replay buffer."""

from __future__ import annotations

from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs import ExplorationType

#: Keys a transition keeps in the replay buffer (the rest of a collector batch is dropped).
BUFFER_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "terminated"),
    ("next", "done"),
)



def make_buffer(size: int, device) -> TensorDictReplayBuffer:
    """A uniform replay buffer of ``size`` transitions on ``device``; no default batch size
    (the learner draws several batches in one ``sample`` call)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(size, device=device),
                                  sampler=RandomSampler())


def make_collector(env, actor, cfg, frames_done: int, device) -> Collector:
    """An endless collector of ``cfg.frames_per_batch`` frames a batch, with the random
    warm-up that remains after ``frames_done`` frames (a resume does not repeat it)."""
    random_left = max(0, cfg.init_random_frames - frames_done)
    if random_left:
        random_left = -(-random_left // cfg.frames_per_batch) * cfg.frames_per_batch
    return Collector(env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=-1,
                     init_random_frames=random_left or None, policy_device=device,
                     env_device=env.device, storing_device=device,
                     exploration_type=ExplorationType.RANDOM)
