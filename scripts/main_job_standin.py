"""The main job's configurator on the exact stand-in of its lower level: what PPO reaches when J
is exact (or exact plus noise), with no inner learner.

    python scripts/main_job_standin.py                       # seeds 0-9, noise 0, 0.3 and 1.0
    python scripts/main_job_standin.py --sigmas 0 --seeds 0 1 --out /tmp/standin

configs/default.yaml's upper level and PPO (grid head, 8 lanes, 31 outer iterations), each lane
J from ``envs.standins.reacher_episode_lane`` on the oracle's 11 x 11 grid (the exact J of a
Reacher-scale episode; docs/bilevel.md, "The change cost"), plus Gaussian noise of standard
deviation sigma on every J the configurator sees. The final evaluation is the main job's: S of
PPO's most probable moves against the grid oracle. Writes <out>/main_job_standin.csv (one row
per sigma and seed) and main_job_standin_summary.csv (per sigma: n, IQM, median and mean
[95% CI], rliable); docs/benchmarks.md renders its table from the first.
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bilevel_torchrl.config import compose, load_config  # noqa: E402
from bilevel_torchrl.console import count, path_arg, real  # noqa: E402
from bilevel_torchrl.envs import TabularLane  # noqa: E402
from bilevel_torchrl.envs.standins import reacher_episode_lane  # noqa: E402
from bilevel_torchrl.experiments.intervals import ci_text, summarize_rows  # noqa: E402
from bilevel_torchrl.factory import make_configurator  # noqa: E402
from bilevel_torchrl.lower import PerLane  # noqa: E402
from bilevel_torchrl.records import atomic_write_csv  # noqa: E402
from bilevel_torchrl.seeding import seed_everything  # noqa: E402
from bilevel_torchrl.trainer import NestedTrainer, final_evaluation  # noqa: E402


class NoisyLane(TabularLane):
    """A stand-in lane whose J is the exact one plus N(0, sigma^2) noise at every reading."""

    sigma = 0.0

    def evaluate(self) -> float:
        return float(self.returns[self.index]) + self.sigma * float(torch.randn(()))


def run(sigma: float, seed: int) -> dict:
    cfg = load_config(compose("default", [f"trainer.seed={seed}", "trainer.progress=false",
                                          "trainer.tensorboard=false", "trainer.oracle_every=0",
                                          "trainer.warmup_frames=0", "upper.phase_frames=0",
                                          "trainer.figure_every=0"]))
    base = reacher_episode_lane(11, cfg.upper.bounds, cfg.reacher.max_episode_steps)
    seed_everything(seed)
    lanes = []
    for _ in range(cfg.trainer.lanes):
        lane = NoisyLane(base.points, base.returns, bounds=cfg.upper.bounds)
        lane.sigma = sigma
        lanes.append(lane)
    trainer = NestedTrainer(cfg.trainer, cfg.upper, PerLane(lanes),
                            make_configurator(cfg, obs_dim=3))
    trainer.run()
    fe = final_evaluation(trainer)
    return {"sigma": sigma, "seed": seed, "final_S": fe["normalized_score"],
            "shift_distance": fe["shift_distance"],
            "oracle_plan_shift_distance": fe["oracle_plan_shift_distance"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigmas", type=real(0.0), nargs="+", default=[0.0, 0.3, 1.0])
    ap.add_argument("--seeds", type=count(), nargs="+", default=list(range(10)))
    ap.add_argument("--out", type=path_arg, default=os.path.join(ROOT, "docs"))
    a = ap.parse_args(argv)
    if any(s < 0 for s in a.sigmas):
        ap.error(f"--sigmas: must be >= 0, got {a.sigmas}")
    torch.set_num_threads(1)
    rows = [run(s, seed) for s in a.sigmas for seed in a.seeds]
    summary = summarize_rows(rows, ["final_S"], method="sigma")
    os.makedirs(a.out, exist_ok=True)
    atomic_write_csv(rows, os.path.join(a.out, "main_job_standin.csv"))
    atomic_write_csv(summary, os.path.join(a.out, "main_job_standin_summary.csv"),
                     record_environment=False)
    for r in summary:
        print(f"sigma {r['method']:g}: final evaluation S IQM {ci_text(r)} (n = {r['n']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
