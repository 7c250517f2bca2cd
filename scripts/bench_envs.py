"""Env throughput, side by side in one run.

1. ConfigurableReacher against gymnasium's Reacher-v5 (both through
   ``gymnasium.make``, single env).
2. The TorchRL env of ``make_reacher_env`` (1, 4, 16 sub-envs; ``rollout`` and
   a ``Collector``) against a raw gymnasium ``SyncVectorEnv`` of Reacher-v5.
   With ``--alternatives`` also the batching mechanisms that were not chosen:
   TorchRL's ``GymWrapper`` over a gymnasium ``SyncVectorEnv`` and a ``SerialEnv``
   of single ``GymEnv``s, and a ``ParallelEnv`` of two worker processes.

Every env steps through the same pre-drawn random actions, so that action
sampling (cheap in gymnasium, costly through TorchRL's specs) is not timed.

Measurements are interleaved and repeated; the median of the repeats is
printed, since other processes on a shared machine make single runs noisy.

    python scripts/bench_envs.py [--frames 20000] [--repeats 3] [--alternatives] [--csv F]

``--csv F`` also writes every median as a row (section, num_envs, system, steps_per_s):
docs/envs.md's tables are rendered from docs/bench_envs.csv.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from bilevel_torchrl.console import count, path_arg
from bilevel_torchrl.envs import DENSE_ID, make_reacher_env
from bilevel_torchrl.records import atomic_write_csv

TARGET = (0.1, 0.1)


def action_table(n: int, rows: int = 1000) -> np.ndarray:
    """Pre-drawn random actions ``[rows, n, 2]``: both sides step with the same actions
    and neither pays for sampling, so the figures compare env stepping alone."""
    rng = np.random.default_rng(0)
    return rng.uniform(-1, 1, size=(rows, n, 2)).astype(np.float32)


def gym_single(env_id: str, frames: int, **kwargs) -> float:
    """Steps/s of one gymnasium env, resetting at the time limit."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = action_table(1)[:, 0]
    rows = len(actions)
    t0 = time.perf_counter()
    for i in range(frames):
        _, _, terminated, truncated, _ = env.step(actions[i % rows])
        if terminated or truncated:
            env.reset()
    return frames / (time.perf_counter() - t0)


def gym_vector(n: int, frames: int) -> float:
    """Steps/s (all sub-envs) of a raw SyncVectorEnv of Reacher-v5, autoreset on."""
    env = SyncVectorEnv([lambda: gym.make("Reacher-v5")] * n,
                        autoreset_mode=AutoresetMode.SAME_STEP)
    env.reset(seed=0)
    actions = action_table(n)
    rows = len(actions)
    steps = max(1, frames // n)
    t0 = time.perf_counter()
    for i in range(steps):
        env.step(actions[i % rows])
    return steps * n / (time.perf_counter() - t0)


class TablePolicy(torch.nn.Module):
    """Writes the next row of the pre-drawn action table into the tensordict."""

    def __init__(self, batch_size: torch.Size):
        super().__init__()
        table = action_table(batch_size.numel())
        self.actions = torch.from_numpy(table).reshape(len(table), *batch_size, 2)
        self.i = 0

    def forward(self, td):
        td.set("action", self.actions[self.i % len(self.actions)].clone())
        self.i += 1
        return td


def torchrl_rollout(env, frames: int) -> float:
    n = env.batch_size.numel()
    steps = max(1, frames // n)
    policy = TablePolicy(env.batch_size)
    env.rollout(10, policy, break_when_any_done=False)  # warm-up
    t0 = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return steps * n / (time.perf_counter() - t0)


def torchrl_collector(env, frames: int) -> float:
    from torchrl.collectors import Collector

    n = env.batch_size.numel()
    per_batch = 50 * n
    total = max(per_batch, frames // per_batch * per_batch)
    collector = Collector(env, TablePolicy(env.batch_size), frames_per_batch=per_batch,
                          total_frames=total + per_batch)
    it = iter(collector)
    next(it)  # warm-up batch
    t0 = time.perf_counter()
    got = 0
    for batch in it:
        got += batch.numel()
    rate = got / (time.perf_counter() - t0)
    collector.shutdown()
    return rate


def gymwrapper_vector(n: int):
    from torchrl.envs import (
        Compose,
        DoubleToFloat,
        GymWrapper,
        InitTracker,
        RewardSum,
        StepCounter,
        TransformedEnv,
    )

    vec = SyncVectorEnv([lambda: gym.make(DENSE_ID, target=TARGET)] * n,
                        autoreset_mode=AutoresetMode.DISABLED)
    return TransformedEnv(GymWrapper(vec), Compose(DoubleToFloat(), StepCounter(),
                                                   InitTracker(), RewardSum()))


def serial_gymenv(n: int):
    from torchrl.envs import (
        Compose,
        DoubleToFloat,
        GymEnv,
        InitTracker,
        RewardSum,
        SerialEnv,
        StepCounter,
        TransformedEnv,
    )

    env = SerialEnv(n, lambda: GymEnv(DENSE_ID, target=TARGET))
    return TransformedEnv(env, Compose(DoubleToFloat(), StepCounter(), InitTracker(),
                                       RewardSum()))


def parallel_envs(n: int):
    """Two worker processes, each with a ReacherBatchEnv of n / 2 sub-envs."""
    from functools import partial

    from torchrl.envs import ParallelEnv

    return ParallelEnv(2, partial(make_reacher_env, target=TARGET, num_envs=n // 2))


def timed_then_closed(make, frames: int) -> float:
    env = make()
    try:
        return torchrl_rollout(env, frames)
    finally:
        env.close()


def median_of(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=count(1), default=20000, help="env steps per measurement")
    parser.add_argument("--repeats", type=count(1), default=3, help="measurements per figure")
    parser.add_argument("--alternatives", action="store_true",
                        help="also time the batching mechanisms not chosen")
    parser.add_argument("--csv", type=path_arg, default=None, help="also write the medians to this CSV")
    args = parser.parse_args()
    rows = []

    def keep(section, n, system, sps):
        rows.append(dict(section=section, num_envs=n, system=system, steps_per_s=sps,
                         frames=args.frames, repeats=args.repeats,
                         threads=torch.get_num_threads()))
    warnings.filterwarnings("ignore")
    torch.manual_seed(0)
    np.random.seed(0)
    print(f"torch threads: {torch.get_num_threads()}, frames/measurement: {args.frames}, "
          f"repeats: {args.repeats} (median)")

    # 1. gymnasium single env, the two envs interleaved in every repeat.
    v5, cr = [], []
    for _ in range(args.repeats):
        v5.append(gym_single("Reacher-v5", args.frames))
        cr.append(gym_single(DENSE_ID, args.frames, target=TARGET))
    v5, cr = statistics.median(v5), statistics.median(cr)
    keep("single", 1, "Reacher-v5", v5)
    keep("single", 1, "ConfigurableReacher", cr)
    print("\n== gymnasium, single env (steps/s) ==")
    print(f"{'Reacher-v5':>28}: {v5:10.0f}")
    print(f"{'ConfigurableReacher':>28}: {cr:10.0f}   ratio {cr / v5:5.2f}x "
          f"(overhead {100 * (v5 / cr - 1):+.1f}% time per step; aim <= +10%)")

    # 2. TorchRL batch vs raw gymnasium vector env.
    print("\n== TorchRL make_reacher_env vs gymnasium SyncVectorEnv(Reacher-v5) (steps/s) ==")
    head = f"{'num_envs':>8} {'gym vector':>11} {'torchrl rollout':>16} {'ratio':>6} " \
           f"{'collector':>10} {'ratio':>6}"
    if args.alternatives:
        head += f" {'GymWrapper(SyncVec)':>20} {'SerialEnv(GymEnv)':>18} {'ParallelEnv(2)':>15}"
    print(head + "   (ratio = gym vector / torchrl; aim <= 2)")
    for n in (1, 4, 16):
        env = make_reacher_env(target=TARGET, seed=0, num_envs=n)
        raw, roll, coll = [], [], []
        for _ in range(args.repeats):
            raw.append(gym_vector(n, args.frames))
            roll.append(torchrl_rollout(env, args.frames))
            coll.append(torchrl_collector(env, args.frames))
        raw, roll, coll = (statistics.median(x) for x in (raw, roll, coll))
        for name, sps in (("gym vector", raw), ("TorchRL rollout", roll), ("collector", coll)):
            keep("batched", n, name, sps)
        line = f"{n:>8} {raw:>11.0f} {roll:>16.0f} {raw / roll:>6.2f} {coll:>10.0f} " \
               f"{raw / coll:>6.2f}"
        if args.alternatives:
            gw = median_of(lambda n=n: torchrl_rollout(gymwrapper_vector(n), args.frames),
                           args.repeats)
            se = median_of(lambda n=n: torchrl_rollout(serial_gymenv(n), args.frames // 2),
                           args.repeats)
            pe = float("nan")
            if n >= 2:
                pe = median_of(lambda n=n: timed_then_closed(lambda: parallel_envs(n),
                                                             args.frames // 2), args.repeats)
            line += f" {gw:>20.0f} {se:>18.0f} {pe:>15.0f}"
            for name, sps in (("GymWrapper(SyncVectorEnv)", gw), ("SerialEnv(GymEnv)", se),
                              ("ParallelEnv(2 workers)", pe)):
                keep("batched", n, name, sps)
        print(line)
    if args.csv:
        atomic_write_csv(rows, args.csv)


if __name__ == "__main__":
    main()
