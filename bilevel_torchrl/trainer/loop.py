"""NestedTrainer: the one module that knows both levels. It holds the schedule only.

    for each outer iteration:
        (every oracle_every iterations) J on the grid and the grid oracle's W*
        roll out the upper MDP (``upper.UpperMDP``) on every lane for K outer steps:
            the configurator picks b_k for every lane                (upper level)
            one executor call: configure, inner phase, J per lane    (lower level)
            R_k = +/-J - lambda_cost ||b_k||                         (cross-level reward)
        one configurator (PPO) update over all lanes x K transitions
        callbacks: log both levels, draw figures, write a checkpoint

The configurator never sees the inner learners and vice versa: the trainer hands
shifts to the executor and returns J to the configurator. Dashboards, checkpoints,
progress bars and stop signals hang on the loop as callbacks (``callbacks``).
"""

from __future__ import annotations

import copy
import time

import torch
from tensordict import TensorDict

from ..box import ConfigBox
from ..checkpoint import CheckpointError
from ..lower import GroupFailure, LaneGroup, SerialExecutor
from ..outer import normalized_score
from ..seeding import rng_state, set_rng_state
from ..upper import UpperConfig, UpperMDP, UpperState
from .callbacks import default_callbacks, warn
from .config import TrainerConfig
from .episode import Interrupted, collect
from .figures import trajectory_figure
from .final import final_configuration
from .persistence import ResumePoint, counter, load_entry, read_checkpoint
from .reference import AfterPhase, has_solution, make_reference_oracle, measure
from .warmup import warm_up


class NestedTrainer:
    """Coordinates a configurator and the lower level (an executor of lane groups).

    Args:
        cfg: the nested loop's config.
        upper: the upper MDP (max_shift, K = horizon, lambda_cost, reset, bounds,
            objective, N = phase_frames, observation features).
        lower: an executor (``lower.SerialExecutor`` / ``lower.RayExecutor``) with ``cfg.lanes``
            lanes, or one :class:`~bilevel_torchrl.lower.GroupLanes` (run as one group here).
        configurator: a PPO configurator or a baseline (``act``/``update``/``state_dict``);
            None with ``cfg.configurator == "grid_oracle"`` uses the trainer's grid oracle.
        run_dir: where TensorBoard events and checkpoints go (None: nothing is written).
        resolved_config: the whole run's config, stored in every checkpoint.
        callbacks: extra :class:`~bilevel_torchrl.trainer.Callback` objects, fired after the
            default ones (progress bars, stop signals, dashboard, checkpoints).
        box: the configuration space (``box.ConfigBox``, any d); None is Reacher's target
            box ``[-upper.bounds, upper.bounds]^2``. Up to ``GRID_ORACLE_MAX_DIM`` dimensions
            the reference is the exact grid oracle on an n^d grid; above, the sampling oracle
            (cross-entropy search on the same J: a reference, not an optimum).
    """

    def __init__(self, cfg: TrainerConfig, upper: UpperConfig, lower, configurator,
                 run_dir: str | None = None, resolved_config: dict | None = None,
                 callbacks: list | None = None, box: ConfigBox | None = None):
        if not hasattr(lower, "step"):  # GroupLanes: one group in this process
            lower = SerialExecutor([LaneGroup(lower, inner_reset=upper.inner_reset)])
        mismatched = [g.index for g in getattr(lower, "groups", [])
                      if getattr(g, "inner_reset", upper.inner_reset) != upper.inner_reset]
        if mismatched:
            raise ValueError(f"lower level: lane group(s) {mismatched} were built with another "
                             f"inner_reset than upper.inner_reset={upper.inner_reset!r}")
        if lower.num_lanes != cfg.lanes:
            raise ValueError(f"lower level: has {lower.num_lanes} lanes, TrainerConfig.lanes is "
                             f"{cfg.lanes}")
        self.cfg, self.upper = cfg, upper
        self.executor, self.configurator = lower, configurator
        self.run_dir = run_dir
        self.resolved_config = resolved_config or {}
        # Global RNGs are seeded once, before any part is built (factory.make_trainer);
        # the trainer's own draws (reset configurations) use this generator.
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.mdp = UpperMDP(upper, lower, generator=self.gen, return_scale=cfg.reward_scale, box=box)
        self.box = self.mdp.box
        self.iteration = 0
        self.outer_steps = 0  # per lane: iteration * K + k
        self.inner_frames = 0  # summed over lanes
        self.history: list[dict] = []
        self._stop = False
        self.stop_signal: int | None = None  # the signal that asked for the stop, if one did
        self.partial: dict | None = None
        self.group_files: list[dict] | None = None  # the last checkpoint's lane-group files
        self.group_restarts = 0
        self.last_checkpoint: str | None = None
        self.resumed_from: str | None = None  # the checkpoint a resume continued from
        self.warmed_up = False  # trainer.warmup_frames done (before the first iteration)
        self.run_lock = None  # the run folder's lock (trainer.run_folder), released by close
        # check(saved_config, source): raises when a checkpoint's config is not this run's
        # experiment (the factory sets config.check_resume against the run's config)
        self.resume_check = None
        start = self.mdp.start if upper.reset_mode == "fixed" else None
        self.oracle, self.oracle_kind, self.grid_sizes = make_reference_oracle(cfg, upper, self.box,
                                                                              start)
        self.grid_n = None if self.grid_sizes is None else self.grid_sizes[0]
        if configurator is None:
            if cfg.configurator != "grid_oracle":
                raise ValueError(f"configurator: None needs TrainerConfig.configurator='grid_oracle', "
                                 f"got {cfg.configurator!r}")
            self.configurator = self.oracle
        # wall: the run's seconds over its outer iterations (references, logging and
        # checkpoints included; building and Ray start-up not), summed over resumes
        self.timings = {"inner": 0.0, "update": 0.0, "reference": 0.0, "wall": 0.0}
        self.callbacks = default_callbacks(self) + list(callbacks or [])

    def _fire(self, event: str, *args) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(self, *args)

    # ------------------------------------------------------------------ pieces
    def observation(self, targets: torch.Tensor, k: int, J: torch.Tensor) -> torch.Tensor:
        """The configurator's view (the upper MDP's observation)."""
        return self.mdp.observation(UpperState(targets, J, k))

    def collect(self, deterministic: bool = False) -> TensorDict:
        """One outer episode per lane (:func:`~.episode.collect`): a TensorDict ``[lanes, K]``."""
        return collect(self, deterministic)

    def reference(self) -> dict:
        """J on the grid from the current inner learner(s), and the oracle's W* and W_fixed
        (:func:`~.reference.measure`). With ``upper.inner_reset: per_episode`` the lane groups
        first reload the learner every outer episode starts from, so that the oracle plans
        on that learner."""
        t0 = time.perf_counter()
        if self.upper.inner_reset == "per_episode" and hasattr(self.executor, "restart"):
            # the learner every episode starts from, as the next reset reloads it anyway
            self.executor.restart()
        episodes = self.cfg.reference_episodes or self.cfg.eval_episodes
        source = self.executor if not self.cfg.reference_phase_frames else \
            AfterPhase(self.executor, self.cfg.reference_phase_frames, lambda: self._stop)
        out = measure(self.oracle, self.oracle_kind, self.grid_sizes, source, self.upper,
                      episodes)
        self.timings["reference"] += time.perf_counter() - t0
        return out

    @staticmethod
    def discounted_return(batch: TensorDict, lam: float) -> torch.Tensor:
        """sum_k lam^k R_k per lane (raw rewards), ``[lanes]``."""
        R = batch["next", "raw_reward"].squeeze(-1)
        disc = lam ** torch.arange(R.shape[1], dtype=R.dtype)
        return (R * disc).sum(-1)

    # ------------------------------------------------------------------ the loop
    def run(self) -> list[dict]:
        """Run outer iterations until ``cfg.outer_iterations`` (or a stop signal)."""
        self._fire("on_run_start")
        try:
            # Only an executor that can replace a dead group re-runs an iteration from here.
            can_restore = hasattr(self.executor, "restore")
            mark = time.perf_counter()
            while self.iteration < self.cfg.outer_iterations and not self._stop:
                restore = self._driver_state() if can_restore else None
                try:
                    # inside the recovery: a group lost before the first checkpoint is rebuilt
                    # fresh, and the restored driver state warms it up again
                    if not self.warmed_up and self.cfg.warmup_frames:
                        warm_up(self)
                        if self._stop:  # cut short: nothing is saved, a rerun starts over
                            break
                    self.warmed_up = True
                    stats = self.run_iteration()
                except Interrupted:  # mid-iteration: checkpoint the episode so far
                    self.timings["wall"] += time.perf_counter() - mark
                    self._fire("on_interrupt")
                    break
                except GroupFailure as err:
                    self._recover(err, restore)
                    continue
                # since the previous iteration's end: its logging and checkpoint count here
                now = time.perf_counter()
                self.timings["wall"] += now - mark
                mark = now
                stats["time/wall_s"] = self.timings["wall"]
                self.history.append(stats)
                self._fire("on_iteration_end", stats)
        finally:
            self._fire("on_run_end")
        return self.history

    def _recover(self, err: GroupFailure, restore: dict) -> None:
        """A lane group's process died: replace the groups from the last checkpoint's files
        (or rebuild them, before the first one) and re-run the outer iteration."""
        if not hasattr(self.executor, "restore") or self.group_restarts >= self.cfg.max_group_restarts:
            raise err
        self.group_restarts += 1
        warn(f"{err}; restarting the lane groups from "
             f"{self.last_checkpoint or 'the run start'} and re-running outer iteration "
             f"{self.iteration + 1} ({self.group_restarts} of {self.cfg.max_group_restarts})")
        self.executor.restore(self.run_dir, self.group_files)
        self._load_driver_state(restore)

    def run_iteration(self) -> dict:
        cfg, up = self.cfg, self.upper
        t_start = time.perf_counter()
        refresh = cfg.oracle_every > 0 and self.iteration % cfg.oracle_every == 0
        if self.partial is not None:  # resuming this iteration: its reference is done
            ref = self.partial.get("ref", {})
        # The grid oracle acts on the reference, so it needs one before its first step.
        elif refresh or (self.configurator is self.oracle
                         and not has_solution(self.oracle, self.oracle_kind)):
            ref = self.reference()
        else:
            ref = {}
        self._fire("on_iteration_start")
        try:
            batch = self.collect()
        except Interrupted:
            self.partial["ref"] = ref
            raise
        t0 = time.perf_counter()
        ppo = self.configurator.update(batch) if getattr(self.configurator, "learns", True) else {}
        prefix = getattr(self.configurator, "log_prefix", "ppo")
        self.timings["update"] += time.perf_counter() - t0
        elapsed = time.perf_counter() - t_start
        ret = self.discounted_return(batch, up.upper_discount)
        stats = {
            "episode_return": float(ret.mean()),
            "episode_return_undiscounted": float(batch["next", "raw_reward"].sum(1).mean()),
            "J_mean": float(batch["next", "J"].mean()),
            "J_final": float(batch["next", "J"][:, -1].mean()),
            # standard error of J over its evaluation episodes, mean over lanes and steps
            "J_stderr": float(batch["next", "J_stderr"].nanmean()),
            **({} if getattr(self.configurator, "places", False) else  # a teacher pays none
               {"cost_mean": float(batch["next", "cost"].mean())}),
            "shift_norm_mean": float(batch["next", "shift"].norm(dim=-1).mean()),
            **final_configuration(self.box, batch),
            "time/outer_steps_per_s": cfg.lanes * up.horizon / max(elapsed, 1e-9),
            **ref,
        }
        if "oracle_W_star" in ref:
            stats["oracle_gap"] = ref["oracle_W_star"] - stats["episode_return"]
            # S = (R - W_fixed) / (W* - W_fixed): 0 is staying put, 1 the grid oracle
            stats["normalized_score"] = normalized_score(
                stats["episode_return"], ref["oracle_W_fixed"], ref["oracle_W_star"])
            if "oracle_W_star_fresh" in ref:  # against the oracle's path on fresh episodes
                stats["normalized_score_fresh"] = normalized_score(
                    stats["episode_return"], ref["oracle_W_fixed"], ref["oracle_W_star_fresh"])
        self.iteration += 1
        self.last_batch, self.last_update = batch, ppo
        stats.update({f"{prefix}/{k}": val for k, val in ppo.items()})
        stats.update(iteration=self.iteration, outer_steps=self.outer_steps,
                     inner_frames=self.inner_frames)
        return stats

    def trajectory_figure(self, batch: TensorDict):
        """Each lane's configurations over the outer episode ``batch`` (``figures``)."""
        return trajectory_figure(self.box, self.oracle, self.oracle_kind, self.grid_sizes, batch,
                                 self.iteration)

    # --------------------------------------------------------------- checkpoints
    def _driver_state(self) -> dict:
        """The driver's side of the run (everything but the lane groups), copied. The history's
        records are never changed once written, so its list is copied, not each record: a
        deep copy of it at every iteration grew with the run."""
        state = copy.deepcopy({
            "iteration": self.iteration,
            "outer_steps": self.outer_steps,
            "inner_frames": self.inner_frames,
            "configurator": self.configurator.state_dict(),
            "grid_J": getattr(self.oracle, "J", None),
            "sampling": self.oracle.state_dict() if self.oracle_kind == "sampling" else None,
            "rng": rng_state(),
            "trainer_gen": self.gen.get_state(),
            "timings": dict(self.timings),
            "partial": self.partial,  # an outer iteration cut short by a stop request
            "warmed_up": self.warmed_up,
        })
        state["history"] = list(self.history)
        return state

    def _load_driver_state(self, state: dict) -> None:
        # each entry checked against the run: one line naming the one that does not fit
        self.iteration, self.outer_steps, self.inner_frames = (
            counter(state, k) for k in ("iteration", "outer_steps", "inner_frames"))
        load_entry("configurator", self.configurator.load_state_dict, state.get("configurator"))
        if state.get("grid_J") is not None:
            load_entry("grid_J", self._load_grid_J, state["grid_J"])
        if state.get("sampling") is not None and self.oracle_kind == "sampling":
            load_entry("sampling", self.oracle.load_state_dict, state["sampling"])
        load_entry("rng", set_rng_state, state.get("rng"))
        load_entry("trainer_gen", self.gen.set_state, state.get("trainer_gen"))
        if not isinstance(state.get("history"), list):
            raise CheckpointError(f"checkpoint entry history: must be a list, got "
                                  f"{type(state.get('history')).__name__}")
        self.history = list(state["history"])
        self.partial = state.get("partial")
        self.warmed_up = bool(state.get("warmed_up", True))  # older checkpoints: past it
        self.timings.update(state.get("timings", {}))

    def _load_grid_J(self, J) -> None:
        want = self.oracle.points.shape[:1] if hasattr(self.oracle, "points") else None
        if not isinstance(J, torch.Tensor) or (want is not None and J.shape != want):
            raise ValueError(f"expected a tensor of shape {list(want or [])}, got "
                             f"{list(getattr(J, 'shape', [])) or type(J).__name__}")
        self.oracle.refresh(J)

    def state_dict(self, groups: list[dict] | None = None) -> dict:
        """Everything a resume needs: the driver's state, the config and the list of lane-group
        files (``groups``: ``{"file", "sha256"}`` each, relative to the run folder)."""
        state = self._driver_state()
        state.update(kind="bilevel_torchrl.NestedTrainer", config=self.resolved_config,
                     groups=groups if groups is not None else self.group_files)
        return state

    def load_state_dict(self, state: dict, run_dir: str | None = None) -> None:
        """Restore a :meth:`state_dict`; the lane groups from their files under ``run_dir``
        (older checkpoints held the lower level inline, under ``inner``)."""
        if state.get("groups"):
            load_entry("groups", self.executor.load, run_dir or self.run_dir, state["groups"])
            self.group_files = state["groups"]
        elif state.get("inner"):
            inner = state["inner"]
            G = len(getattr(self.executor, "sizes", [1]))
            subs = inner["lanes"] if G > 1 and "lanes" in inner else [inner]
            if len(subs) != G:
                raise CheckpointError(f"the checkpoint's lower level has {len(subs)} learner(s), "
                                      f"this run has inner.lane_groups={G}")
            self.executor.load_states([{"lanes": s, "rng": state["rng"]} for s in subs])
        self._load_driver_state(state)

    def resume(self, point: ResumePoint | str) -> str:
        """Continue from a checkpoint: a run folder (its newest good checkpoint) or a file, or
        a :class:`~.persistence.ResumePoint` already read (and checked against the run's
        config, as ``factory.make_trainer(cfg, resume=...)`` does). Returns its path."""
        if isinstance(point, str):  # a ResumePoint was checked by whoever read it
            point = read_checkpoint(point)
            if self.resume_check is not None:
                self.resume_check(point.state.get("config") or {}, point.path)
        self.load_state_dict(point.state, point.run_dir)
        # the last good checkpoint until this run writes one (a full disk, a summary)
        self.resumed_from = self.last_checkpoint = point.path
        return point.path

    def request_stop(self, signum: int | None = None) -> None:
        """End the current inner phase after its current update, checkpoint the outer
        iteration in progress, and return from ``run`` (the SIGINT/SIGTERM handler, which
        passes its signal: ``stop_signal``, for the script's exit status)."""
        self._stop = True
        if signum is not None and self.stop_signal is None:
            self.stop_signal = int(signum)
        self.executor.request_stop()

    def close(self) -> None:
        """Release the lower level (the executor's groups: envs, actors) and the run folder."""
        try:
            self.executor.close()
        finally:
            if self.run_lock is not None:
                self.run_lock.release()
                self.run_lock = None
