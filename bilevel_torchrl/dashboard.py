"""TensorBoard layout for both levels.

Two event folders under ``<run_dir>/tb``, one per clock, so that no chart ever
mixes them and a resume can purge each clock's steps separately:

    tb/outer   ``outer/...`` tags against outer steps (per lane: iteration * K + k)
    tb/inner   ``inner/...`` tags against inner frames (summed over lanes)

A custom-scalars layout ("bilevel" tab) ties the two levels together.
"""

from __future__ import annotations

import os

from torch.utils.tensorboard import SummaryWriter

LAYOUT = {
    "bilevel": {
        "upper return and J": ["Multiline", ["outer/episode_return", "outer/J_mean",
                                              "outer/oracle_W_star", "outer/oracle_W_star_fresh",
                                              "outer/oracle_W_fixed"]],
        "J's noise": ["Multiline", ["outer/J_stderr", "outer/J_grid_stderr",
                                    "outer/J_grid_neighbour_diff"]],
        "cost and shifts": ["Multiline", ["outer/cost_mean", "outer/shift_norm_mean"]],
        "gap to the grid oracle": ["Multiline", ["outer/oracle_gap"]],
        "normalized score": ["Multiline", ["outer/normalized_score",
                                           "outer/normalized_score_fresh"]],
        "PPO": ["Multiline", ["outer/ppo/loss_objective", "outer/ppo/loss_critic",
                              "outer/ppo/entropy"]],
        "inner learning": ["Multiline", ["inner/eval_return", "inner/episode_return"]],
        "inner losses": ["Multiline", ["inner/loss_actor", "inner/loss_qvalue",
                                        "inner/loss_alpha"]],
        "speed": ["Multiline", ["inner/fps", "inner/ups", "outer/time/outer_steps_per_s"]],
    }
}


class Dashboard:
    """Two SummaryWriters (outer and inner clocks); ``purge`` drops steps a resume redoes."""

    def __init__(self, run_dir: str, enabled: bool = True, purge_outer: int | None = None,
                 purge_inner: int | None = None):
        self.enabled = enabled
        self.outer = self.inner = None
        if not enabled:
            return
        root = os.path.join(run_dir, "tb")
        self.outer = SummaryWriter(os.path.join(root, "outer"), purge_step=purge_outer)
        self.inner = SummaryWriter(os.path.join(root, "inner"), purge_step=purge_inner)
        if purge_outer is None:  # a fresh run: write the layout once
            self.outer.add_custom_scalars(LAYOUT)

    def log_outer(self, scalars: dict, step: int, prefix: str = "outer/") -> None:
        if self.enabled:
            for k, val in scalars.items():
                self.outer.add_scalar(prefix + k, float(val), step)

    def log_inner(self, scalars: dict, frames: int, prefix: str = "inner/") -> None:
        if self.enabled:
            for k, val in scalars.items():
                self.inner.add_scalar(prefix + k, float(val), frames)

    def histogram(self, tag: str, values, step: int) -> None:
        if self.enabled and len(values):
            self.outer.add_histogram(tag, values, step)

    def figure(self, tag: str, fig, step: int) -> None:
        if self.enabled:
            self.outer.add_figure(tag, fig, step, close=True)

    def flush(self) -> None:
        if self.enabled:
            self.outer.flush()
            self.inner.flush()

    def close(self) -> None:
        if self.enabled:
            self.outer.close()
            self.inner.close()
