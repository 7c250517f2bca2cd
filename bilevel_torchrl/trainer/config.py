"""The nested loop's typed config: :class:`TrainerConfig`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .. import _validate as v
from .. import plugins

TEACHER_KINDS = ("domain_randomization", "plr", "robust_plr", "accel")
CONFIGURATORS = ("ppo", "fixed", "random", "grid_oracle", "paired", *TEACHER_KINDS)
#: The most lanes a run takes: each holds its own envs and J evaluations.
MAX_LANES = 4096


@dataclass
class TrainerConfig:
    """The nested loop: how many outer iterations, lanes, and what to log and keep."""

    outer_iterations: int = 10
    """Outer iterations (one configurator update each) of the whole run."""

    lanes: int = 4
    """Independent outer-episode streams per outer iteration (the PPO batch is lanes x K)."""

    eval_episodes: int = 2
    """Inner evaluation episodes per lane behind each J (deterministic actions)."""

    configurator: str = "ppo"
    """"ppo" (learned), or a baseline: "fixed" (delta = 0), "random", "grid_oracle"; or a
    teacher that places configurations itself (``teacher``, docs/teachers.md):
    "domain_randomization", "plr", "robust_plr", "accel"; or "paired" (``outer.paired``: a PPO
    adversary rewarded by the regret of a protagonist against an antagonist, one lane group
    each; with ``inner.lane_groups: 1`` the run has 2 x ``lanes`` lanes, ``lanes`` per
    learner). Or a user's own (docs/extending.md):
    a name a plugin registered (``plugins.register_configurator``), or ``"module:Class"`` of a
    module named in ``plugins``; the run is recorded and labelled by this string."""

    configurator_args: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments passed to a user's configurator (``"module:Class"`` or a registered
    name) besides the documented ones (box, lanes, seed, obs_dim, upper, device); empty for
    the shipped ones."""

    reward_scale: float = 1.0
    """Upper rewards are multiplied by this before the PPO update (logs show raw ones)."""

    oracle_grid: int = 0
    """Grid points per axis of the grid oracle (and of the J heatmap); 0: spacing =
    ``upper.max_shift``, so that each of the oracle's shifts moves one grid cell."""

    oracle_shifts: int = 3
    """Shifts per axis of the grid oracle's discrete action set (odd: includes 0)."""

    oracle_every: int = 1
    """Re-evaluate J on the grid and the oracle's W* every this many iterations (0: never;
    the grid_oracle configurator always refreshes at this rate, at least once)."""

    reference_episodes: int = 0
    """Inner evaluation episodes behind each grid point's J in the grid reference, shared
    among the lane groups (0: ``eval_episodes``). Enough of them make J's standard error
    (logged as ``outer/J_grid_stderr``) smaller than the J difference between neighbouring
    grid cells (``outer/J_grid_neighbour_diff``), so that the oracle's choices are not noise.
    The oracle's chosen path is then evaluated again on as many fresh episodes
    (``outer/oracle_W_star_fresh``)."""

    reference_phase_frames: int = 0
    """0: the grid reference evaluates J of the learner as it stands. > 0: J at each grid
    point after an inner phase of this many frames per lane there, from the learner every
    outer episode starts from (the learner put back afterwards): the J an adapting episode
    sees at its first outer step (set it to ``upper.phase_frames``). Later steps of an
    episode have trained along their path as well, which this J does not hold."""

    figure_every: int = 5
    """Draw target trajectories over the J heatmap every this many iterations (0: never)."""

    seed: int = 0
    """Seeds torch, NumPy, Python and the trainer's own generator, in one place."""

    keep_checkpoints: int = 3
    """Checkpoints kept in <run_dir>/checkpoints (the newest ones)."""

    progress: bool = True
    """tqdm bars for outer iterations and, nested, the outer steps of each."""

    tensorboard: bool = True
    """Write TensorBoard events under <run_dir>/tb."""

    warmup_frames: int = 0
    """Inner frames per lane that the learner trains before the first outer iteration, in
    phases of ``upper.phase_frames`` at configurations drawn uniformly over the box (no J,
    no configurator step): a learner that has seen the whole box, so that the J landscape
    the configurator and the reference see is not only where the first episodes went. Part
    of the run's wall time and inner frames; a resumed run does not warm up again."""

    final_evaluation: bool = False
    """After the last iteration, ``scripts/train_bilevel.py`` evaluates the trained
    configurator (``trainer.final``): the grid reference on the final learner and one
    deterministic outer episode per lane, whose S (against W* and W*_fresh) it prints and
    writes to summary.json under ``final_evaluation``. Nothing of it is checkpointed."""

    max_group_restarts: int = 3
    """Times a run replaces lane groups whose process died (executor: ray) and re-runs the
    outer iteration from the last checkpoint, before it gives up."""

    def __post_init__(self):
        o = "TrainerConfig"
        self.outer_iterations = v.integer(f"{o}.outer_iterations", self.outer_iterations, 1)
        self.lanes = v.integer(f"{o}.lanes", self.lanes, 1, MAX_LANES)
        self.eval_episodes = v.integer(f"{o}.eval_episodes", self.eval_episodes, 1,
                                       v.MAX_EPISODES)
        if not (self.configurator in CONFIGURATORS or plugins.is_spec(self.configurator)
                or self.configurator in plugins.CONFIGURATORS):
            raise ValueError(f"{o}.configurator: must be one of "
                             f"{CONFIGURATORS + tuple(plugins.CONFIGURATORS)}, a name registered "
                             f"by a module in plugins, or 'module:Class', got "
                             f"{self.configurator!r}")
        if not isinstance(self.configurator_args, dict) or \
                not all(isinstance(k, str) for k in self.configurator_args):
            raise ValueError(f"{o}.configurator_args: must be a mapping of names to values, got "
                             f"{self.configurator_args!r}")
        if self.configurator_args and self.configurator in CONFIGURATORS:
            raise ValueError(f"{o}.configurator_args: only a user's configurator takes them "
                             f"(trainer.configurator={self.configurator!r}), got "
                             f"{self.configurator_args!r}")
        self.reward_scale = v.real(f"{o}.reward_scale", self.reward_scale, low=0.0, low_open=True)
        self.oracle_grid = v.integer(f"{o}.oracle_grid", self.oracle_grid, 0,
                                     v.MAX_GRID_AXIS)
        if self.oracle_grid == 1:
            raise ValueError(f"{o}.oracle_grid: must be 0 (auto) or >= 2, got 1")
        self.oracle_shifts = v.integer(f"{o}.oracle_shifts", self.oracle_shifts, 2,
                                       v.MAX_GRID_AXIS)
        self.oracle_every = v.integer(f"{o}.oracle_every", self.oracle_every, 0)
        self.reference_episodes = v.integer(f"{o}.reference_episodes", self.reference_episodes,
                                            0, v.MAX_EPISODES)
        self.figure_every = v.integer(f"{o}.figure_every", self.figure_every, 0)
        self.reference_phase_frames = v.integer(f"{o}.reference_phase_frames",
                                                self.reference_phase_frames, 0)
        self.seed = v.integer(f"{o}.seed", self.seed, 0)
        self.keep_checkpoints = v.integer(f"{o}.keep_checkpoints", self.keep_checkpoints, 1,
                                          v.MAX_EPOCHS)
        self.progress = v.boolean(f"{o}.progress", self.progress)
        self.tensorboard = v.boolean(f"{o}.tensorboard", self.tensorboard)
        self.max_group_restarts = v.integer(f"{o}.max_group_restarts",
                                            self.max_group_restarts, 0, v.MAX_EPOCHS)
        self.warmup_frames = v.integer(f"{o}.warmup_frames", self.warmup_frames, 0)
        self.final_evaluation = v.boolean(f"{o}.final_evaluation", self.final_evaluation)


def paired_errors(tr: TrainerConfig, lane_groups: int, reset_mode: str,
                  objective: str) -> list[str]:
    """What PAIRED needs (``trainer.configurator=paired``): two lane groups (the protagonist's
    and the antagonist's, half the lanes each) that start on one configuration, its regret
    as the adversary's only objective, and no judge of a shift policy against the grid
    oracle (which would average both learners): robustness.py judges the protagonist."""
    if tr.configurator != "paired":
        return []
    errors = []
    if lane_groups != 2:
        errors.append(f"inner.lane_groups: PAIRED trains a protagonist and an antagonist, one "
                      f"lane group each, so it must be 2, got {lane_groups}")
    if tr.lanes > MAX_LANES:
        errors.append(f"trainer.lanes: PAIRED's two learners have {tr.lanes} lanes in all, "
                      f"more than {MAX_LANES}")
    if tr.lanes % 2:
        errors.append(f"trainer.lanes: PAIRED pairs a protagonist's lane with an antagonist's, "
                      f"so it must be even, got {tr.lanes}")
    if reset_mode != "fixed":
        errors.append(f"upper.reset_mode: both learners of a pair must start on one "
                      f"configuration, so it must be 'fixed' for PAIRED, got {reset_mode!r}")
    if objective != "cooperative":
        errors.append(f"upper.objective: PAIRED's adversary is rewarded by the regret, not by "
                      f"the upper MDP's objective; leave it 'cooperative', got {objective!r}")
    if tr.final_evaluation:
        errors.append("trainer.final_evaluation: PAIRED's student is judged by "
                      "scripts/robustness.py (the grid oracle's J would average both "
                      "learners); set it false")
    if tr.oracle_every:
        errors.append(f"trainer.oracle_every: a grid reference would average both learners' "
                      f"J; set it 0 for PAIRED, got {tr.oracle_every}")
    return errors


def teacher_errors(tr: TrainerConfig, inner_kind: str, env_id: str | None, teacher,
                   inner_reset: str = "none", hurl: bool = False) -> list[str]:
    """What a teacher needs (``trainer.configurator`` in :data:`TEACHER_KINDS`): scores from
    the SAC learner (the buffer teachers) of the env's own reward (no HuRL), replays for
    robust PLR and ACCEL, a success rate for learnability, one learner over the run (no
    ``upper.inner_reset``), and no final evaluation (a teacher has no shift policy)."""
    kind, errors = tr.configurator, []
    if kind not in TEACHER_KINDS:
        return errors
    if inner_reset != "none":
        errors.append(f"upper.inner_reset: a teacher trains one learner over the whole run "
                      f"(its buffer scores that learner); got {inner_reset!r}")
    if hurl and kind != "domain_randomization":
        errors.append(f"sac.hurl.enabled: the critic of HuRL's reshaped MDP does not score the "
                      f"env's reward; trainer.configurator={kind!r} needs plain SAC")
    if tr.final_evaluation:
        errors.append(f"trainer.final_evaluation: the final evaluation scores a shift policy "
                      f"against the grid oracle; trainer.configurator={kind!r} is a teacher "
                      f"(judge it with scripts/robustness.py); set it false")
    if kind != "domain_randomization" and inner_kind != "sac":
        errors.append(f"inner.kind: trainer.configurator={kind!r} scores configurations from "
                      f"the SAC learner's critic; got {inner_kind!r}")
    if teacher is None:
        return errors
    if kind in ("robust_plr", "accel") and teacher.replay_prob == 0:
        errors.append(f"teacher.replay_prob: {kind} trains on replayed configurations only, "
                      f"so it must be > 0, got 0")
    if teacher.score == "learnability" and env_id is not None:
        errors.append(f"teacher.score: 'learnability' needs a success rate (Reacher, env.id "
                      f"null), got env.id={env_id!r}")
    return errors
