"""NestedTrainer: the one module that knows both levels.

Schedule (time units as in docs/bilevel.md):

    for each outer iteration:
        reset each lane's configuration (fixed start or uniform over the box)
        for k in 0..K-1 (outer steps):
            the configurator picks b_k for every lane         (upper level)
            requested target = clip(target + clip(b_k))
            the inner env(s) are configured                   (lower level)
            an inner phase runs: N inner frames per lane      (lower level)
            J is evaluated per lane                           (lower level)
            R_k = +/-J - lambda_cost ||b_k||                  (cross-level reward)
        one configurator (PPO) update over all lanes x K transitions
        log both levels; write a checkpoint

The configurator never sees the inner learner and vice versa: the trainer
hands shifts down and returns J up.
"""

from __future__ import annotations

import inspect
import os
import signal
import time
from dataclasses import dataclass

import torch
from tensordict import TensorDict

from . import _validate as v
from .checkpoint import load_latest, save_run_checkpoint
from .dashboard import Dashboard
from .envs.config import ConfiguratorConfig
from .envs.oracles import grid_points
from .guards import check_finite
from .objective import change_cost, configurator_reward, next_target
from .outer.baselines import GridOracleConfigurator, shift_grid
from .plotting import pyplot
from .seeding import rng_state, set_rng_state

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
        self.figure_every = v.integer(f"{o}.figure_every", self.figure_every, 0)
        self.seed = v.integer(f"{o}.seed", self.seed, 0)
        self.keep_checkpoints = v.integer(f"{o}.keep_checkpoints", self.keep_checkpoints, 1)
        self.progress = v.boolean(f"{o}.progress", self.progress)
        self.tensorboard = v.boolean(f"{o}.tensorboard", self.tensorboard)


def observation_dim(upper: ConfiguratorConfig) -> int:
    """Size of the configurator's observation: the target, then ``upper.features``."""
    return 2 + len(upper.features)


def oracle_grid_size(cfg: TrainerConfig, upper: ConfiguratorConfig) -> int:
    """Grid points per axis: ``cfg.oracle_grid``, or (0) spacing = ``upper.max_shift``."""
    return cfg.oracle_grid or int(round(2 * upper.bounds / upper.max_shift)) + 1


class Interrupted(Exception):
    """A stop request cut an outer iteration short (its state is in ``trainer.partial``)."""


class NestedTrainer:
    """Coordinates a configurator and a lane oracle (the inner learner(s)).

    Args:
        cfg: the nested loop's config.
        upper: the upper MDP (max_shift, K = horizon, lambda_cost, reset, bounds,
            objective, inner_frames N, observation features).
        oracle: a :class:`~bilevel_torchrl.lanes.LaneOracle` with ``cfg.lanes`` lanes.
        configurator: a PPO configurator or a baseline (``act``/``update``/``state_dict``);
            None with ``cfg.configurator == "grid_oracle"`` uses the trainer's grid oracle.
        run_dir: where TensorBoard events and checkpoints go (None: nothing is written).
        resolved_config: the whole run's config, stored in every checkpoint.
    """

    def __init__(self, cfg: TrainerConfig, upper: ConfiguratorConfig, oracle, configurator,
                 run_dir: str | None = None, resolved_config: dict | None = None):
        if oracle.num_lanes != cfg.lanes:
            raise ValueError(f"oracle: has {oracle.num_lanes} lanes, TrainerConfig.lanes is "
                             f"{cfg.lanes}")
        self.cfg, self.upper = cfg, upper
        self.oracle, self.configurator = oracle, configurator
        self.run_dir = run_dir
        self.resolved_config = resolved_config or {}
        # Global RNGs are seeded once, before any part is built (factory.make_trainer);
        # the trainer's own draws (reset configurations) use this generator.
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.iteration = 0
        self.outer_steps = 0  # per lane: iteration * K + k
        self.inner_frames = 0  # summed over lanes
        self.history: list[dict] = []
        self.dashboard: Dashboard | None = None
        self._stop = False
        self.partial: dict | None = None
        # Oracles that accept should_stop can end an inner phase early on SIGINT/SIGTERM.
        self._stoppable = "should_stop" in inspect.signature(oracle.train).parameters
        self.grid_n = oracle_grid_size(cfg, upper)
        self.grid = GridOracleConfigurator(
            grid_points(self.grid_n, upper.bounds), shift_grid(upper.max_shift, cfg.oracle_shifts),
            upper.max_shift, upper.bounds, upper.lambda_cost, upper.upper_discount,
            upper.horizon, upper.objective)
        if configurator is None:
            if cfg.configurator != "grid_oracle":
                raise ValueError(f"configurator: None needs TrainerConfig.configurator='grid_oracle', "
                                 f"got {cfg.configurator!r}")
            self.configurator = self.grid
        self.timings = {"inner": 0.0, "evaluate": 0.0, "update": 0.0, "reference": 0.0}

    # ------------------------------------------------------------------ pieces
    def observation(self, targets: torch.Tensor, k: int, J: torch.Tensor) -> torch.Tensor:
        """The configurator's view: target / bounds, then the optional features."""
        feats = [targets / self.upper.bounds]
        for f in self.upper.features:
            if f == "time":
                feats.append(torch.full((targets.shape[0], 1), k / self.upper.horizon))
            else:
                feats.append(J.reshape(-1, 1) * self.cfg.reward_scale)
        return torch.cat(feats, -1).float()

    def reset_targets(self) -> torch.Tensor:
        L, b = self.cfg.lanes, self.upper.bounds
        if self.upper.reset_mode == "fixed":
            return torch.tensor(self.upper.start_target, dtype=torch.float32).expand(L, 2).clone()
        return ((torch.rand(L, 2, generator=self.gen) * 2 - 1) * b).float()

    def collect(self, pbar=None, deterministic: bool = False) -> TensorDict:
        """One outer episode per lane: a TensorDict ``[lanes, K]`` of outer transitions.

        ``deterministic`` asks the configurator for its mean shift (evaluation). A stop
        request (SIGINT/SIGTERM) ends the current inner phase early, after its current
        update; the episode so far is kept in ``self.partial`` and :class:`Interrupted` is
        raised, so that :meth:`run` can checkpoint it and a resume can finish it.
        """
        up, L, K = self.upper, self.cfg.lanes, self.upper.horizon
        p, self.partial = self.partial, None
        if p is None:
            targets = self.oracle.configure(self.reset_targets())
            J = self.oracle.evaluate() if "return" in up.features else torch.zeros(L)
            p = {"k": 0, "steps": [], "targets": targets, "J": J, "pending": None,
                 "frames_done": 0}
        steps, targets, J = list(p["steps"]), p["targets"], p["J"]
        for k in range(p["k"], K):
            if p["pending"] is None or k > p["k"]:
                td = TensorDict({"observation": self.observation(targets, k, J),
                                 "target": targets.clone(),
                                 "step": torch.full((L,), k, dtype=torch.long)}, batch_size=[L])
                td = self.configurator.act(td, deterministic)                # propose shifts
                requested, shift = next_target(targets, td["action"].cpu().float(),
                                               up.max_shift, up.bounds)
                td["shift"] = shift
                targets = self.oracle.configure(requested)                   # configure
                done_before = 0
            else:  # resuming an inner phase that a stop request cut short
                td, done_before = p["pending"], p["frames_done"]
                shift = td["shift"]
            t0 = time.perf_counter()
            inner = self.inner_phase(up.inner_frames - done_before)          # inner phase
            self.timings["inner"] += time.perf_counter() - t0
            ran = int((inner or {}).pop("lane_frames", up.inner_frames - done_before))
            self.inner_frames += ran * L
            if done_before + ran < up.inner_frames:  # stopped inside the phase
                self.partial = {"k": k, "steps": steps, "targets": targets, "J": J,
                                "pending": td, "frames_done": done_before + ran}
                raise Interrupted
            t1 = time.perf_counter()
            J = self.oracle.evaluate().float()                               # evaluate J
            self.timings["evaluate"] += time.perf_counter() - t1
            check_finite(f"outer iteration {self.iteration + 1}, outer step {k}", J=J,
                         **{f"inner/{n}": val for n, val in (inner or {}).items()})
            if (inner or {}).get("mujoco_warnings"):
                _warn(f"MuJoCo reported {inner['mujoco_warnings']} instability warning(s) in the "
                      f"inner phase of outer step {k} (iteration {self.iteration + 1})")
            R = configurator_reward(J, shift, up.lambda_cost, up.objective)   # upper reward
            done = torch.full((L, 1), k == K - 1)
            td["next"] = TensorDict({
                "observation": self.observation(targets, k + 1, J),
                "reward": (R * self.cfg.reward_scale).reshape(L, 1),
                "raw_reward": R.reshape(L, 1),
                "J": J.reshape(L, 1),
                "cost": change_cost(shift, up.lambda_cost).reshape(L, 1),
                "shift": shift,
                "target": targets.clone(),
                "done": done, "terminated": done.clone(),  # K steps is the whole upper MDP
                "truncated": torch.zeros_like(done),
            }, batch_size=[L])
            steps.append(td)
            self.outer_steps += 1
            if self.dashboard:
                self.dashboard.log_inner({**(inner or {}), "eval_return": float(J.mean())},
                                         self.inner_frames)
            if pbar is not None:
                pbar.update(1)
                pbar.set_postfix(J=f"{float(J.mean()):.3f}")
            if self._stop and k < K - 1:  # stop between two outer steps
                self.partial = {"k": k + 1, "steps": steps, "targets": targets, "J": J,
                                "pending": None, "frames_done": 0}
                raise Interrupted
        return torch.stack(steps, dim=1)

    def inner_phase(self, frames: int) -> dict:
        """``oracle.train(frames)``, told to stop early on a stop request when it can."""
        if self._stoppable:
            return self.oracle.train(frames, should_stop=lambda: self._stop)
        return self.oracle.train(frames)

    def reference(self) -> dict:
        """J on the grid from the current inner learner(s), and the grid oracle's W*."""
        t0 = time.perf_counter()
        J_grid = self.oracle.evaluate_at(self.grid.points.float())
        W = self.grid.refresh(J_grid)
        if self.upper.reset_mode == "fixed":
            w_star = float(W[self.grid.snap(torch.tensor([self.upper.start_target]))].mean())
        else:  # uniform resets: the mean over the grid (draws no random numbers)
            w_star = float(W.mean())
        self.timings["reference"] += time.perf_counter() - t0
        return {"oracle_W_star": w_star, "J_grid_max": float(J_grid.max()),
                "J_grid_min": float(J_grid.min())}

    @staticmethod
    def discounted_return(batch: TensorDict, lam: float) -> torch.Tensor:
        """sum_k lam^k R_k per lane (raw rewards), ``[lanes]``."""
        R = batch["next", "raw_reward"].squeeze(-1)
        disc = lam ** torch.arange(R.shape[1], dtype=R.dtype)
        return (R * disc).sum(-1)

    # ------------------------------------------------------------------ the loop
    def run(self) -> list[dict]:
        """Run outer iterations until ``cfg.outer_iterations`` (or a stop signal)."""
        cfg = self.cfg
        if self.run_dir and cfg.tensorboard and self.dashboard is None:
            resumed = self.iteration > 0
            # Steps up to the checkpoint's counters are kept; later ones (written after
            # the checkpoint by a run that then died) are purged and written again.
            self.dashboard = Dashboard(self.run_dir,
                                       purge_outer=self.outer_steps + 1 if resumed else None,
                                       purge_inner=self.inner_frames + 1 if resumed else None)
        bars = _bars(cfg.progress, cfg.outer_iterations, self.iteration, self.upper.horizon)
        old = _install_stop_handlers(self)
        try:
            while self.iteration < cfg.outer_iterations and not self._stop:
                try:
                    self.history.append(self.run_iteration(bars))
                except Interrupted:  # mid-iteration: checkpoint the episode so far
                    self.save(partial=True)
                    break
                self.save()
                if bars:
                    bars[0].update(1)
        finally:
            _restore_handlers(old)
            for b in bars or []:
                b.close()
            if self.dashboard:
                self.dashboard.flush()
        return self.history

    def run_iteration(self, bars=None) -> dict:
        cfg, up = self.cfg, self.upper
        t_start = time.perf_counter()
        refresh = cfg.oracle_every > 0 and self.iteration % cfg.oracle_every == 0
        if self.partial is not None:  # resuming this iteration: its reference is done
            ref = self.partial.get("ref", {})
        # The grid oracle acts on the reference, so it needs one before its first step.
        elif refresh or (self.configurator is self.grid and self.grid.policies is None):
            ref = self.reference()
        else:
            ref = {}
        if bars:
            bars[1].reset()
        try:
            batch = self.collect(bars[1] if bars else None)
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
            "cost_mean": float(batch["next", "cost"].mean()),
            "shift_norm_mean": float(batch["next", "shift"].norm(dim=-1).mean()),
            "target_x_final": float(batch["next", "target"][:, -1, 0].mean()),
            "target_y_final": float(batch["next", "target"][:, -1, 1].mean()),
            "time/outer_steps_per_s": cfg.lanes * up.horizon / max(elapsed, 1e-9),
            **ref,
        }
        if "oracle_W_star" in ref:
            stats["oracle_gap"] = ref["oracle_W_star"] - stats["episode_return"]
        if self.dashboard:
            self.dashboard.log_outer(stats, self.outer_steps)
            self.dashboard.log_outer(ppo, self.outer_steps, prefix="outer/ppo/")
            if cfg.figure_every and self.iteration % cfg.figure_every == 0 and self.grid.J is not None:
                self.dashboard.figure("outer/targets_over_J", self.trajectory_figure(batch),
                                      self.outer_steps)
        self.iteration += 1
        stats.update({f"ppo/{k}": val for k, val in ppo.items()})
        stats.update(iteration=self.iteration, outer_steps=self.outer_steps,
                     inner_frames=self.inner_frames)
        self.last_batch = batch
        return stats

    def trajectory_figure(self, batch: TensorDict):
        """Each lane's targets (start dot, end star) over the heatmap of the grid's J."""
        plt = pyplot()
        n, b = self.grid_n, self.upper.bounds
        J = self.grid.J.reshape(n, n).T.numpy()  # grid_points is x-major
        fig, ax = plt.subplots(figsize=(5, 4.3))
        im = ax.imshow(J, origin="lower", extent=(-b, b, -b, b), cmap="viridis")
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

    # --------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Everything a resume needs: both levels, counters, RNG states and the config."""
        inner = self.oracle.state_dict() if hasattr(self.oracle, "state_dict") else {}
        return {
            "kind": "bilevel_torchrl.NestedTrainer",
            "config": self.resolved_config,
            "iteration": self.iteration,
            "outer_steps": self.outer_steps,
            "inner_frames": self.inner_frames,
            "configurator": self.configurator.state_dict(),
            "inner": inner,
            "grid_J": self.grid.J,
            "rng": rng_state(),
            "trainer_gen": self.gen.get_state(),
            "history": self.history,
            "timings": dict(self.timings),
            "partial": self.partial,  # an outer iteration cut short by a stop request
        }

    def load_state_dict(self, state: dict) -> None:
        self.iteration = int(state["iteration"])
        self.outer_steps = int(state["outer_steps"])
        self.inner_frames = int(state["inner_frames"])
        self.configurator.load_state_dict(state["configurator"])
        if state.get("inner") and hasattr(self.oracle, "load_state_dict"):
            self.oracle.load_state_dict(state["inner"])
        if state.get("grid_J") is not None:
            self.grid.refresh(state["grid_J"])
        set_rng_state(state["rng"])
        self.gen.set_state(state["trainer_gen"])
        self.history = list(state["history"])
        self.partial = state.get("partial")
        self.timings.update(state.get("timings", {}))

    def save(self, partial: bool = False) -> str | None:
        """Checkpoint ``ckpt_<iteration>.pt``, or ``ckpt_<iteration>p.pt`` for an outer
        iteration in progress (``iteration`` counts the finished ones)."""
        if not self.run_dir:
            return None
        self.last_checkpoint = save_run_checkpoint(self.state_dict(), self.run_dir,
                                                   self.iteration, self.cfg.keep_checkpoints,
                                                   partial=partial)
        return self.last_checkpoint

    def resume(self, path: str) -> str:
        """Load the newest good checkpoint of a run folder (or a file); returns its path."""
        state, used, skipped = load_latest(path)
        for s in skipped:
            print(f"warning: skipped checkpoint: {s}")
        if self.resolved_config:  # fields a resumed run cannot change: one ConfigError
            from .config import check_resume

            check_resume(state.get("config") or {}, self.resolved_config, used)
        self.load_state_dict(state)
        return used

    def request_stop(self) -> None:
        """Finish the current outer iteration, checkpoint, and return from ``run``."""
        self._stop = True


def _warn(msg: str) -> None:
    from tqdm.auto import tqdm

    tqdm.write(f"warning: {msg}")


def _bars(enabled: bool, total: int, done: int, K: int):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    outer = tqdm(total=total, initial=done, desc="outer iterations", position=0)
    inner = tqdm(total=K, desc="  outer steps (inner phases)", position=1, leave=False)
    return [outer, inner]


def _install_stop_handlers(trainer: NestedTrainer):
    if os.name != "posix":
        return None
    try:
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def handler(signum, frame):
            trainer.request_stop()

        for s in old:
            signal.signal(s, handler)
        return old
    except ValueError:  # not the main thread
        return None


def _restore_handlers(old) -> None:
    for s, h in (old or {}).items():
        signal.signal(s, h)
