"""TensorBoard layout for both levels.

Two event folders under ``<run_dir>/tb``, one per clock, so that no chart ever
mixes them and a resume can purge each clock's steps separately:

    tb/outer   ``outer/...`` tags against outer steps (per lane: iteration * K + k)
    tb/inner   ``inner/...`` tags against inner frames (summed over lanes)

A custom-scalars layout ("bilevel" tab) ties the two levels together.
"""

from __future__ import annotations

import math
import os

from torch.utils.tensorboard import SummaryWriter

#: Every tag a run writes, with what it means: ``(run, tag, meaning)``, ``*`` one name of a
#: family. The docs' table (docs/bilevel.md, "TensorBoard") is rendered from this list, and a
#: test checks that the tags of real runs all match it (:func:`undocumented`).
TAGS = (
    ("outer", "outer/episode_return", "discounted upper return per outer episode, mean over lanes"),
    ("outer", "outer/episode_return_undiscounted", "the same, undiscounted"),
    ("outer", "outer/J_mean", "J over the episode's outer steps and lanes"),
    ("outer", "outer/J_final", "J after the episode's last inner phase"),
    ("outer", "outer/J_stderr", "J's standard error over its evaluation episodes, mean over lanes "
     "and steps (with 2 or more evaluation episodes)"),
    ("outer", "outer/cost_mean", "the change cost per outer step (a configurator's; a teacher "
     "places configurations and pays none)"),
    ("outer", "outer/shift_norm_mean", "the size of the change per outer step"),
    ("outer", "outer/target_x_final", "Reacher: where the episodes end, mean over lanes"),
    ("outer", "outer/target_y_final", "Reacher: the same, y"),
    ("outer", "outer/config_final/*", "a configuration space: where the episodes end, one tag per "
     "parameter"),
    ("outer", "outer/oracle_W_star", "the grid oracle's K-step return W* on the reference's J"),
    ("outer", "outer/oracle_W_star_fresh", "the oracle's chosen path on fresh episodes: W* "
     "without the maximum over noise"),
    ("outer", "outer/oracle_W_fixed", "the K-step return of never moving, on the same J grid"),
    ("outer", "outer/oracle_gap", "W* minus the episode's upper return"),
    ("outer", "outer/normalized_score", "S = (R - W_fixed) / (W* - W_fixed): 0 is staying put, 1 "
     "the grid oracle; left out where W* = W_fixed (undefined)"),
    ("outer", "outer/normalized_score_fresh", "the same against W*_fresh"),
    ("outer", "outer/J_grid_max", "the largest J of the reference's grid"),
    ("outer", "outer/J_grid_min", "the smallest"),
    ("outer", "outer/J_grid_stderr", "median standard error of the grid's J"),
    ("outer", "outer/J_grid_neighbour_diff", "median J difference between neighbouring cells"),
    ("outer", "outer/time/outer_steps_per_s", "outer steps per second of the iteration"),
    ("outer", "outer/time/wall_s", "the run's seconds so far"),
    ("outer", "outer/ppo/*", "PPO's update: loss_objective, loss_critic, loss_entropy, entropy, "
     "kl_approx, clip_fraction, grad_norm, log_std, advantage_mean, value_target_mean"),
    ("outer", "outer/teacher/*", "a teacher's statistics (train_steps, eval_only_steps, "
     "buffer_size, score_*, ...) and its buffer's histograms (buffer_scores, buffer_<param>)"),
    ("outer", "outer/paired/*", "PAIRED: regret (max_e J_antagonist - mean_e J_protagonist per "
     "outer step, mean over pairs), J_protagonist, J_antagonist, J_antagonist_max, and its "
     "adversary's PPO update (as outer/ppo/*)"),
    ("outer", "outer/<log_prefix>/*", "a user's configurator: what its update returns, under its "
     "log_prefix (docs/extending.md)"),
    ("outer", "outer/targets_over_J", "an image: each lane's path over J's heatmap"),
    ("inner", "inner/eval_return", "J after each inner phase"),
    ("inner", "inner/J_stderr", "its standard error (with 2 or more evaluation episodes)"),
    ("inner", "inner/episode_return", "the training episodes' return"),
    ("inner", "inner/loss_qvalue", "SAC's critic loss"),
    ("inner", "inner/loss_actor", "SAC's actor loss"),
    ("inner", "inner/loss_alpha", "SAC's temperature loss"),
    ("inner", "inner/alpha", "SAC's temperature"),
    ("inner", "inner/entropy", "the policy's entropy"),
    ("inner", "inner/lam", "HuRL's lambda (1 without HuRL)"),
    ("inner", "inner/skipped_updates", "updates skipped for a non-finite loss (sac.nonfinite)"),
    ("inner", "inner/fps", "inner frames per second"),
    ("inner", "inner/ups", "SAC updates per second"),
    ("inner", "inner/frames", "the learner's frames so far"),
    ("inner", "inner/updates", "the learner's updates so far"),
    ("inner", "inner/collect_s", "seconds of the phase spent collecting"),
    ("inner", "inner/update_s", "seconds of the phase spent in updates"),
    ("inner", "inner/scores/*", "the teachers' scores of each lane's configuration "
     "(positive_value_loss, value_mean, return_max, success_rate where the task has one) "
     "and J_max, the best of J's evaluation episodes"),
)


def undocumented(tags, log_prefix: str = "ppo") -> list[str]:
    """The tags of ``tags`` that match no entry of :data:`TAGS` (``<log_prefix>`` the run's
    configurator's)."""
    import fnmatch

    pats = [t.replace("<log_prefix>", log_prefix) for _, t, _ in TAGS]
    return [t for t in tags if not any(fnmatch.fnmatchcase(t, p) for p in pats)]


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


def _log(writer, scalars: dict, step: int, prefix: str) -> None:
    """The finite ones of ``scalars``: an undefined figure (S where W* = W_fixed, a standard
    error of one episode) is left out of the chart rather than drawn as NaN."""
    for k, val in scalars.items():
        val = float(val)
        if math.isfinite(val):
            writer.add_scalar(prefix + k, val, step)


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
            _log(self.outer, scalars, step, prefix)

    def log_inner(self, scalars: dict, frames: int, prefix: str = "inner/") -> None:
        if self.enabled:
            _log(self.inner, scalars, frames, prefix)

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
