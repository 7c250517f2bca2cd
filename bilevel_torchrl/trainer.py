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
from dataclasses import dataclass

import torch
from tensordict import TensorDict

from . import _validate as v
from .box import GRID_ORACLE_MAX_DIM, ConfigBox
from .checkpoint import CheckpointError, load_latest
from .envs.config import ConfiguratorConfig
from .executors import GroupFailure, LaneGroup, SerialExecutor
from .outer.baselines import GridOracleConfigurator, SamplingOracle, normalized_score
from .plotting import pyplot
from .seeding import rng_state, set_rng_state
from .upper import UpperMDP, UpperState

CONFIGURATORS = ("ppo", "fixed", "random", "grid_oracle")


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
    """"ppo" (learned), or a baseline: "fixed" (delta = 0), "random", "grid_oracle"."""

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

    max_group_restarts: int = 3
    """Times a run replaces lane groups whose process died (executor: ray) and re-runs the
    outer iteration from the last checkpoint, before it gives up."""

    def __post_init__(self):
        o = "TrainerConfig"
        self.outer_iterations = v.integer(f"{o}.outer_iterations", self.outer_iterations, 1)
        self.lanes = v.integer(f"{o}.lanes", self.lanes, 1)
        self.eval_episodes = v.integer(f"{o}.eval_episodes", self.eval_episodes, 1)
        self.configurator = v.choice(f"{o}.configurator", self.configurator, CONFIGURATORS)
        self.reward_scale = v.real(f"{o}.reward_scale", self.reward_scale, low=0.0, low_open=True)
        self.oracle_grid = v.integer(f"{o}.oracle_grid", self.oracle_grid, 0)
        if self.oracle_grid == 1:
            raise ValueError(f"{o}.oracle_grid: must be 0 (auto) or >= 2, got 1")
        self.oracle_shifts = v.integer(f"{o}.oracle_shifts", self.oracle_shifts, 2)
        self.oracle_every = v.integer(f"{o}.oracle_every", self.oracle_every, 0)
        self.reference_episodes = v.integer(f"{o}.reference_episodes", self.reference_episodes, 0)
        self.figure_every = v.integer(f"{o}.figure_every", self.figure_every, 0)
        self.seed = v.integer(f"{o}.seed", self.seed, 0)
        self.keep_checkpoints = v.integer(f"{o}.keep_checkpoints", self.keep_checkpoints, 1)
        self.progress = v.boolean(f"{o}.progress", self.progress)
        self.tensorboard = v.boolean(f"{o}.tensorboard", self.tensorboard)
        self.max_group_restarts = v.integer(f"{o}.max_group_restarts", self.max_group_restarts, 0)


def oracle_grid_size(cfg: TrainerConfig, upper: ConfiguratorConfig) -> int:
    """Grid points per axis of Reacher's target box: ``cfg.oracle_grid``, or (0) spacing =
    ``upper.max_shift`` (any box: ``ConfigBox.grid_sizes``)."""
    return cfg.oracle_grid or int(round(2 * upper.bounds / upper.max_shift)) + 1


def neighbour_diff(J: torch.Tensor, n) -> float:
    """The median |J difference| between neighbouring cells of the grid (``n`` points per
    axis, or one size per axis; the first axis slowest, as ``ConfigBox.grid``): the
    resolution J's standard error has to beat."""
    sizes = (int(n), int(n)) if isinstance(n, int) else tuple(int(x) for x in n)
    g = torch.as_tensor(J, dtype=torch.float64).reshape(sizes)
    d = torch.cat([g.diff(dim=i).abs().reshape(-1) for i in range(g.ndim) if sizes[i] > 1])
    return float(d.median())


class Interrupted(Exception):
    """A stop request cut an outer iteration short (its state is in ``trainer.partial``)."""


class NestedTrainer:
    """Coordinates a configurator and the lower level (an executor of lane groups).

    Args:
        cfg: the nested loop's config.
        upper: the upper MDP (max_shift, K = horizon, lambda_cost, reset, bounds,
            objective, inner_frames N, observation features).
        lower: an executor (``executors.SerialExecutor`` / ``RayExecutor``) with ``cfg.lanes``
            lanes, or one :class:`~bilevel_torchrl.lanes.LaneOracle` (run as one group here).
        configurator: a PPO configurator or a baseline (``act``/``update``/``state_dict``);
            None with ``cfg.configurator == "grid_oracle"`` uses the trainer's grid oracle.
        run_dir: where TensorBoard events and checkpoints go (None: nothing is written).
        resolved_config: the whole run's config, stored in every checkpoint.
        callbacks: extra :class:`~bilevel_torchrl.callbacks.Callback` objects, fired after the
            default ones (progress bars, stop signals, dashboard, checkpoints).
        box: the configuration space (``box.ConfigBox``, any d); None is Reacher's target
            box ``[-upper.bounds, upper.bounds]^2``. Up to ``GRID_ORACLE_MAX_DIM`` dimensions
            the reference is the exact grid oracle on an n^d grid; above, the sampling oracle
            (cross-entropy search on the same J: a reference, not an optimum).
    """

    def __init__(self, cfg: TrainerConfig, upper: ConfiguratorConfig, lower, configurator,
                 run_dir: str | None = None, resolved_config: dict | None = None,
                 callbacks: list | None = None, box: ConfigBox | None = None):
        from .callbacks import default_callbacks

        if not hasattr(lower, "step"):  # a lane oracle: one group in this process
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
        self.partial: dict | None = None
        self.group_files: list[dict] | None = None  # the last checkpoint's lane-group files
        self.group_restarts = 0
        self.last_checkpoint: str | None = None
        self.grid = self._reference_oracle()
        if configurator is None:
            if cfg.configurator != "grid_oracle":
                raise ValueError(f"configurator: None needs TrainerConfig.configurator='grid_oracle', "
                                 f"got {cfg.configurator!r}")
            self.configurator = self.grid
        self.timings = {"inner": 0.0, "update": 0.0, "reference": 0.0}
        self.callbacks = default_callbacks(self) + list(callbacks or [])

    def _reference_oracle(self):
        """The grid oracle on the box's n^d grid (d <= GRID_ORACLE_MAX_DIM), else the
        sampling oracle from the reset configuration(s)."""
        cfg, up, box = self.cfg, self.upper, self.box
        if box.dim <= GRID_ORACLE_MAX_DIM:
            self.grid_sizes = box.grid_sizes(cfg.oracle_grid)
            self.grid_n = self.grid_sizes[0]  # points per axis (of the first axis)
            self.oracle_kind = "grid"
            return GridOracleConfigurator(
                box.grid(self.grid_sizes), box.shift_grid(cfg.oracle_shifts), None, None,
                up.lambda_cost, up.upper_discount, up.horizon, up.objective, box=box)
        self.grid_sizes, self.grid_n, self.oracle_kind = None, None, "sampling"
        if up.reset_mode == "fixed":
            starts = self.mdp.start.double().reshape(1, -1)
        else:  # a fixed sample of reset configurations, from a stream of its own
            starts = box.uniform(8, torch.Generator().manual_seed(cfg.seed + 7)).double()
        return SamplingOracle(box, up.lambda_cost, up.upper_discount, up.horizon, up.objective,
                              starts=starts, seed=cfg.seed)

    @property
    def oracle(self):
        """The lower level (the executor); the name older code used."""
        return self.executor

    def _fire(self, event: str, *args) -> None:
        for cb in self.callbacks:
            getattr(cb, event)(self, *args)

    # ------------------------------------------------------------------ pieces
    def observation(self, targets: torch.Tensor, k: int, J: torch.Tensor) -> torch.Tensor:
        """The configurator's view (the upper MDP's observation)."""
        return self.mdp.observation(UpperState(targets, J, k))

    def collect(self, deterministic: bool = False) -> TensorDict:
        """One outer episode per lane: a TensorDict ``[lanes, K]`` of outer transitions.

        ``deterministic`` asks the configurator for its mean shift (evaluation). A stop
        request (SIGINT/SIGTERM) ends the current inner phase early, after its current
        update; the episode so far is kept in ``self.partial`` and :class:`Interrupted` is
        raised, so that :meth:`run` can checkpoint it and a resume can finish it.
        """
        mdp, L, K = self.mdp, self.cfg.lanes, self.upper.horizon
        p, self.partial = self.partial, None
        if p is None:
            p = {"k": 0, "steps": [], "state": mdp.reset(self.inner_frames // L).to_dict(),
                 "pending": None, "frames_done": 0}
        steps, s = list(p["steps"]), UpperState.from_dict(p["state"])
        for k in range(p["k"], K):
            where = f"outer iteration {self.iteration + 1}, outer step {k}"
            t0 = time.perf_counter()
            if p["pending"] is None or k > p["k"]:
                td = TensorDict({"observation": mdp.observation(s), "target": s.targets.clone(),
                                 "step": torch.full((L,), k, dtype=torch.long)}, batch_size=[L])
                td = self.configurator.act(td, deterministic)                # propose shifts
                out, res, shift = mdp.step(s, td["action"], where)          # lower level
                td["shift"] = shift
                done_before = 0
            else:  # resuming an inner phase that a stop request cut short
                td, done_before = p["pending"], p["frames_done"]
                out, res = mdp.finish(s, td["shift"], self.upper.inner_frames - done_before, where)
            self.timings["inner"] += time.perf_counter() - t0
            self.inner_frames += res.frames * L
            if out is None:  # stopped inside the phase
                self.partial = {"k": k, "steps": steps, "state": s.to_dict(), "pending": td,
                                "frames_done": done_before + res.frames}
                raise Interrupted
            R = out.reward
            se = res.J_stderr if res.J_stderr is not None else torch.full((L,), float("nan"))
            td["next"] = TensorDict({
                "observation": mdp.observation(out.state),
                "reward": (R * self.cfg.reward_scale).reshape(L, 1),
                "raw_reward": R.reshape(L, 1),
                "J": out.state.J.reshape(L, 1),
                "J_stderr": se.float().reshape(L, 1),
                "cost": out.cost.reshape(L, 1),
                "shift": out.shift,
                "target": out.state.targets.clone(),
                "done": torch.full((L, 1), out.done),
                "terminated": torch.full((L, 1), out.done),  # K steps is the whole upper MDP
                "truncated": torch.zeros(L, 1, dtype=torch.bool),
            }, batch_size=[L])
            steps.append(td)
            s = out.state
            self.outer_steps += 1
            self._fire("on_outer_step", k, res, out)
            if self._stop and k < K - 1:  # stop between two outer steps
                self.partial = {"k": k + 1, "steps": steps, "state": s.to_dict(),
                                "pending": None, "frames_done": 0}
                raise Interrupted
        return torch.stack(steps, dim=1)

    def reference(self) -> dict:
        """J on the grid from the current inner learner(s), and the grid oracle's W*.

        Each grid point's J is the mean of ``reference_episodes`` evaluation episodes
        (``J_grid_stderr``: the median of their standard errors over the grid, beside
        ``J_grid_neighbour_diff``: the median |J difference| between neighbouring cells).
        W* is the maximum over paths of that J, so it also picks the noise; the chosen
        path is evaluated again on fresh episodes (at the points it visits), giving
        ``oracle_W_star_fresh``, an unbiased estimate of what the oracle's path is worth.
        With ``upper.inner_reset: per_episode`` the lane groups first reload the learner
        every outer episode starts from, so that the oracle plans on that learner.
        """
        t0 = time.perf_counter()
        if self.upper.inner_reset == "per_episode" and hasattr(self.executor, "restart"):
            # the learner every episode starts from, as the next reset reloads it anyway
            self.executor.restart()
        episodes = self.cfg.reference_episodes or self.cfg.eval_episodes
        if self.oracle_kind == "sampling":
            return self._sampling_reference(episodes, t0)
        evaluate = getattr(self.executor, "evaluate_at_stats", None)
        points = self.grid.points.float()
        if evaluate is None:  # an executor without standard errors
            J_grid, se = self.executor.evaluate_at(points, episodes), None
        else:
            J_grid, se = evaluate(points, episodes)
        self.grid.refresh(J_grid)
        mode, start = self.upper.reset_mode, self.upper.start_target
        w_star, w_fixed = self.grid.values_at_reset(mode, start)
        # The chosen path, re-evaluated on fresh episodes at the points it visits.
        starts = self.grid.reset_indices(mode, start)
        visited = torch.unique(self.grid.paths(starts)[:, 1:])
        J_fresh = self.grid.J.clone()
        J_fresh[visited] = torch.as_tensor(
            self.executor.evaluate_at(points[visited], episodes), dtype=torch.float64)
        w_fresh = float(self.grid.policy_values(J_fresh)[starts].mean())
        self.timings["reference"] += time.perf_counter() - t0
        out = {"oracle_W_star": w_star, "oracle_W_star_fresh": w_fresh, "oracle_W_fixed": w_fixed,
               "J_grid_max": float(J_grid.max()), "J_grid_min": float(J_grid.min()),
               "J_grid_neighbour_diff": neighbour_diff(J_grid, self.grid_sizes)}
        if se is not None:
            out["J_grid_stderr"] = float(se.double().median())
        return out

    def _sampling_reference(self, episodes: int, t0: float) -> dict:
        """The sampling oracle's reference (d > GRID_ORACLE_MAX_DIM): W* of the best plans
        found on J from the current learner(s), their value on fresh episodes, W_fixed."""
        def J_fn(points):
            return self.executor.evaluate_at(points.float(), episodes)

        w_star = float(self.grid.solve(J_fn).mean())
        w_fresh = float(self.grid.plan_values(J_fn).mean())
        self.timings["reference"] += time.perf_counter() - t0
        return {"oracle_W_star": w_star, "oracle_W_star_fresh": w_fresh,
                "oracle_W_fixed": float(self.grid.W_fixed.mean()),
                "oracle_evaluations": self.grid.evaluations}

    def _has_reference(self) -> bool:
        return (self.grid.policies if self.oracle_kind == "grid" else self.grid.plans) is not None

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
            while self.iteration < self.cfg.outer_iterations and not self._stop:
                restore = self._driver_state()
                try:
                    stats = self.run_iteration()
                except Interrupted:  # mid-iteration: checkpoint the episode so far
                    self._fire("on_interrupt")
                    break
                except GroupFailure as err:
                    self._recover(err, restore)
                    continue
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
        from .callbacks import warn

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
        elif refresh or (self.configurator is self.grid and not self._has_reference()):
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
            "cost_mean": float(batch["next", "cost"].mean()),
            "shift_norm_mean": float(batch["next", "shift"].norm(dim=-1).mean()),
            **self._final_configuration(batch),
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
        stats.update({f"ppo/{k}": val for k, val in ppo.items()})
        stats.update(iteration=self.iteration, outer_steps=self.outer_steps,
                     inner_frames=self.inner_frames)
        return stats

    def _final_configuration(self, batch: TensorDict) -> dict:
        """The mean final configuration over lanes: ``target_x_final``, ``target_y_final`` on
        Reacher's box, ``config_final/<name>`` on any other."""
        end = batch["next", "target"][:, -1].mean(0)
        if self.box.names == ("x", "y"):
            return {"target_x_final": float(end[0]), "target_y_final": float(end[1])}
        return {f"config_final/{n}": float(x) for n, x in zip(self.box.names, end, strict=True)}

    def trajectory_figure(self, batch: TensorDict):
        """Each lane's targets (start dot, end star) over the heatmap of the grid's J (2-D
        boxes; other dimensions: each configuration parameter against the outer step)."""
        if self.box.dim != 2 or self.oracle_kind != "grid":
            return self._configuration_figure(batch)
        plt = pyplot()
        nx, ny = self.grid_sizes
        J = self.grid.J.reshape(nx, ny).T.numpy()  # the grid is x-major
        (x0, y0), (x1, y1) = self.box.low.tolist(), self.box.high.tolist()
        fig, ax = plt.subplots(figsize=(5, 4.3))
        im = ax.imshow(J, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", aspect="auto")
        fig.colorbar(im, ax=ax, label="J (inner learner)")
        start = batch["target"][:, :1]
        path = torch.cat([start, batch["next", "target"]], 1).numpy()
        for lane in path:
            ax.plot(lane[:, 0], lane[:, 1], "w-", lw=1)
            ax.plot(lane[0, 0], lane[0, 1], "wo", ms=4)
            ax.plot(lane[-1, 0], lane[-1, 1], "r*", ms=8)
        ax.set_title(f"targets over J, iteration {self.iteration}")
        ax.set_xlabel("target x")
        ax.set_ylabel("target y")
        fig.tight_layout()
        return fig

    def _configuration_figure(self, batch: TensorDict):
        """Each configuration parameter of each lane against the outer step (any d)."""
        plt = pyplot()
        path = torch.cat([batch["target"][:, :1], batch["next", "target"]], 1).numpy()
        d = path.shape[-1]
        fig, axes = plt.subplots(1, d, figsize=(3.2 * d, 3.2), squeeze=False)
        for i, ax in enumerate(axes[0]):
            for lane in path:
                ax.plot(range(path.shape[1]), lane[:, i], "-o", ms=3)
            ax.set_ylim(float(self.box.low[i]), float(self.box.high[i]))
            ax.set_xlabel("outer step k")
            ax.set_title(self.box.names[i])
        fig.suptitle(f"configurations, iteration {self.iteration}")
        fig.tight_layout()
        return fig

    # --------------------------------------------------------------- checkpoints
    def _driver_state(self) -> dict:
        """The driver's side of the run (everything but the lane groups), copied."""
        return copy.deepcopy({
            "iteration": self.iteration,
            "outer_steps": self.outer_steps,
            "inner_frames": self.inner_frames,
            "configurator": self.configurator.state_dict(),
            "grid_J": getattr(self.grid, "J", None),
            "sampling": self.grid.state_dict() if self.oracle_kind == "sampling" else None,
            "rng": rng_state(),
            "trainer_gen": self.gen.get_state(),
            "history": self.history,
            "timings": dict(self.timings),
            "partial": self.partial,  # an outer iteration cut short by a stop request
        })

    def _load_driver_state(self, state: dict) -> None:
        self.iteration = int(state["iteration"])
        self.outer_steps = int(state["outer_steps"])
        self.inner_frames = int(state["inner_frames"])
        self.configurator.load_state_dict(state["configurator"])
        if state.get("grid_J") is not None:
            self.grid.refresh(state["grid_J"])
        if state.get("sampling") is not None and self.oracle_kind == "sampling":
            self.grid.load_state_dict(state["sampling"])
        set_rng_state(state["rng"])
        self.gen.set_state(state["trainer_gen"])
        self.history = list(state["history"])
        self.partial = state.get("partial")
        self.timings.update(state.get("timings", {}))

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
            self.executor.load(run_dir or self.run_dir, state["groups"])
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

    def save(self, partial: bool = False) -> str | None:
        """Checkpoint ``ckpt_<iteration>.pt``, or ``ckpt_<iteration>p.pt`` for an outer
        iteration in progress (``iteration`` counts the finished ones), after each lane group
        has written its own file."""
        from .callbacks import save_checkpoint

        return save_checkpoint(self, partial)

    def resume(self, path: str) -> str:
        """Load the newest good checkpoint of a run folder (or a file); returns its path."""
        import os

        state, used, skipped = load_latest(path)
        for s in skipped:
            print(f"warning: skipped checkpoint: {s}")
        if self.resolved_config:  # fields a resumed run cannot change: one ConfigError
            from .config import check_resume

            check_resume(state.get("config") or {}, self.resolved_config, used)
        self.load_state_dict(state, os.path.dirname(os.path.dirname(os.path.abspath(used))))
        return used

    def request_stop(self) -> None:
        """End the current inner phase after its current update, checkpoint the outer
        iteration in progress, and return from ``run`` (the SIGINT/SIGTERM handler)."""
        self._stop = True
        self.executor.request_stop()

    @property
    def stop_requested(self) -> bool:
        return self._stop

    def close(self) -> None:
        """Release the lower level (the executor's groups: envs, actors)."""
        self.executor.close()
