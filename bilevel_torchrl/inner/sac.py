"""The inner (lower-level) SAC learner on TorchRL parts.

``SACLearner`` owns a training env (a ``torchrl.collectors.Collector`` over
it), an evaluation env, a ``TensorDictReplayBuffer`` on a
``LazyTensorStorage``, a TanhNormal actor and two critics with target copies.
Its update path is chosen by ``SACConfig.backend`` (``backends``: TorchRL's ``SACLoss``,
or the same losses fused). It is built on this project's envs by ``build``.

``configure(target)`` moves the target of both envs in place; replay buffer
and weights persist, which is the point of warm starting across configurations.
HuRL (``SACConfig.hurl``) reshapes each sampled batch, never the buffer.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from ..checkpoint import load_checkpoint, save_checkpoint
from ..device import resolve_device
from ..envs import set_targets as reacher_set_targets
from ..seeding import rng_state, seed_everything, set_rng_state
from . import hurl as hurl_mod
from .backends import finite_or_skip, make_backend
from .collect import BUFFER_KEYS, make_buffer, make_collector
from .config import SACConfig
from .evaluation import evaluate_learner
from .networks import make_actor, make_actor_net

#: Most batches drawn by one replay ``sample`` call (bounds the memory of a prefetch).
_PREFETCH = 64

EnvFactory = Callable[..., EnvBase]
"""``make_env(num_envs=..., seed=...) -> EnvBase`` (a batched TorchRL env)."""


class SACLearner:
    """SAC on a batched TorchRL env, warm-started across configurations.

    Args:
        cfg: the learner's settings (validated).
        make_env: ``make_env(num_envs=..., seed=...)`` building the TorchRL env;
            called twice, for training (``cfg.num_envs``) and evaluation
            (``min(cfg.eval_episodes, 10)`` sub-envs).
        set_targets: ``set_targets(env, targets[num_envs, d])``, in place, effective at
            each sub-env's next reset (``bilevel_torchrl.envs.set_targets``, Reacher's target,
            or ``set_env_config``, a configuration space's parameters); needed only by
            ``configure``; ``bilevel_torchrl.envs.set_targets`` (Reacher's target) when None.
        max_episode_steps: the env's time limit, the length of an evaluation rollout.
        success_radius: fingertip-target distance counted as success in ``evaluate``.
        heuristic: a custom HuRL heuristic ``h(obs) -> [B]``; overrides
            ``cfg.hurl.heuristic`` when given.
        targets: the targets ``make_env`` builds the envs with (``[d]`` or
            ``[num_envs, d]``), recorded so checkpoints restore them; None = random.
        config_dim: d, the size of a configuration (2: Reacher's target).
        distance_fn: ``d(obs) -> [...]``, the distance to the goal that ``evaluate``
            compares with ``success_radius`` and the ``distance`` heuristic reads; the
            Reacher's fingertip-target distance by default; None for an env without a
            goal (``evaluate`` then reports no success rate, and ``distance`` is refused).

    Counters: ``frames`` (inner frames collected), ``updates`` (gradient steps),
    ``phase_frames`` (frames since the last ``configure``; drives lam),
    ``num_configures``.
    """

    def __init__(
        self,
        cfg: SACConfig,
        make_env: EnvFactory,
        *,
        set_targets: Callable[[EnvBase, Tensor], Any] | None = None,
        max_episode_steps: int = 50,
        success_radius: float = 0.01,
        heuristic: hurl_mod.Heuristic | None = None,
        targets=None,
        distance_fn: Callable[[Tensor], Tensor] | None = hurl_mod.reacher_distance,
        config_dim: int = 2,
    ) -> None:
        if not isinstance(cfg, SACConfig):
            raise ValueError(f"cfg: must be a SACConfig, got {type(cfg).__name__}")
        if not callable(make_env):
            raise ValueError(f"make_env: must be callable, got {make_env!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) \
                or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: must be an int >= 1, got {max_episode_steps!r}")
        if not (isinstance(success_radius, (int, float)) and success_radius > 0):
            raise ValueError(f"success_radius: must be > 0, got {success_radius!r}")
        if distance_fn is None and heuristic is None and cfg.hurl.enabled \
                and cfg.hurl.heuristic == "distance":
            raise ValueError("hurl.heuristic: 'distance' reads the Reacher's fingertip-target "
                             "distance, and this env has none (use zero, mc or prev_critic)")
        self.cfg = cfg
        self.distance_fn = distance_fn
        self.device = resolve_device(cfg.device)
        if cfg.num_threads:
            torch.set_num_threads(cfg.num_threads)
        seed_everything(cfg.seed)
        self.max_episode_steps = max_episode_steps
        self.success_radius = float(success_radius)
        self._set_targets = set_targets
        self.env = make_env(num_envs=cfg.num_envs, seed=cfg.seed)
        self.eval_num_envs = min(cfg.eval_episodes, 10)
        self.eval_env = make_env(num_envs=self.eval_num_envs, seed=cfg.seed + 10_000)
        obs_spec = self.env.observation_spec["observation"]
        self.action_spec = self.env.action_spec
        self.obs_dim = obs_spec.shape[-1]
        self.act_dim = self.action_spec.shape[-1]
        # A batched env's spec carries the batch dims; nets need the per-env spec.
        single_spec = self.action_spec[(0,) * len(self.env.batch_size)] \
            if len(self.env.batch_size) else self.action_spec
        self.actor_net = make_actor_net(self.obs_dim, self.act_dim, cfg.actor_hidden,
                                        cfg.activation, self.device)
        self.actor = make_actor(self.actor_net, single_spec).to(self.device)
        self.backend = make_backend(cfg, self.actor, self.actor_net, self.obs_dim, self.act_dim,
                                    single_spec, self.device)
        self.buffer = make_buffer(cfg.buffer_size, self.device)
        self._custom_heuristic = heuristic
        self._prev_critic = hurl_mod.PrevCriticHeuristic()
        self.heuristic = heuristic or hurl_mod.make_heuristic(
            cfg, self.success_radius, self.obs_dim, self.device, self._prev_critic)
        self.frames = 0
        self.updates = 0
        self.phase_frames = 0
        self._lam_frames = 0  # phase frames before the last collected batch (drives lam)
        self.num_configures = 0
        self._utd_acc = 0.0
        self._collector: Collector | None = None
        self._iter = None
        self.config_dim = d = int(config_dim)
        self.targets: Tensor | None = None
        if targets is not None:
            t = torch.as_tensor(targets, dtype=torch.float32).reshape(-1, d)
            self.targets = t.expand(cfg.num_envs, d).clone()
        self.timings = {"collect": 0.0, "update": 0.0}

    # ----------------------------------------------------------------- helpers

    def _ensure_collector(self) -> None:
        if self._collector is None:
            self._collector = make_collector(self.env, self.actor, self.cfg, self.frames,
                                             self.device)
            self._iter = iter(self._collector)

    @property
    def lam(self) -> float:
        """The current HuRL mixing coefficient (1 = plain SAC).

        It is lam_n of the schedule iteration ``n`` that the last collected batch began in
        (``n = 1 + frames_before_it // hurl.iter_frames``), so the updates after the batch
        of iteration n use lam_n, as in seed 001's code (lam moves after each iteration).
        """
        return hurl_mod.lam_at_frames(self.cfg.hurl, self._lam_frames)

    def sample_batches(self, k: int = 1) -> list[TensorDictBase]:
        """``k`` replay batches, reshaped by HuRL when lam < 1 (the buffer keeps raw rewards).

        One ``sample`` call draws all ``k * batch_size`` indices (uniform, with
        replacement, like ``k`` separate calls on an unchanged buffer) and is about
        5x cheaper per batch than ``k`` calls; the batches are then split.
        """
        bs = self.cfg.batch_size
        big = self.buffer.sample(batch_size=k * bs)
        lam = self.lam
        if lam < 1.0:
            hurl_mod.reshape_batch(big, self.heuristic, lam, self.cfg.gamma)
        self.backend.set_gamma(lam * self.cfg.gamma)
        return list(big.split(bs)) if k > 1 else [big]

    def sample_batch(self) -> TensorDictBase:
        """One replay batch (see ``sample_batches``)."""
        return self.sample_batches(1)[0]

    def update(self, batch: TensorDictBase | None = None) -> dict[str, Tensor]:
        """One gradient step on ``batch`` (a fresh one when None). A NaN or inf loss raises
        :class:`NonFiniteError`, or with ``nonfinite="skip"`` skips the step."""
        out = self.backend.losses(self.sample_batch() if batch is None else batch)
        total = out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]
        self.updates += 1
        if not finite_or_skip(total, out, self.cfg.nonfinite):
            return {"skipped_updates": torch.ones(())}
        self.backend.step(total)
        return {k: v.detach() for k, v in out.items()}

    # -------------------------------------------------------------- public API

    def train(self, frames: int, should_stop: Callable[[], bool] | None = None
              ) -> dict[str, float]:
        """Collect about ``frames`` inner frames (whole collector batches) and update.

        ``utd_ratio`` updates follow each collected frame (or ``updates_per_batch``
        each collector batch) once ``init_random_frames`` frames are collected.
        Returns mean losses, alpha, entropy, lam, the mean return of the training
        episodes that ended, frames and updates done, and frames/updates per second.
        When ``should_stop()`` turns true the loop ends after the current collector
        batch and its updates (a clean stop).
        """
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
            raise ValueError(f"frames: must be an int >= 0, got {frames!r}")
        self._ensure_collector()
        start_frames, start_updates = self.frames, self.updates
        sums: dict[str, Tensor] = {}
        counts: dict[str, int] = {}
        ep_returns: list[Tensor] = []
        t0 = time.perf_counter()
        t_collect = t_update = 0.0
        while self.frames - start_frames < frames:
            tc = time.perf_counter()
            td = next(self._iter)
            flat = td.reshape(-1)
            done = flat.get(("next", "done")).reshape(-1)
            if done.any():
                ep_returns.append(flat.get(("next", "episode_reward")).reshape(-1)[done])
            self.buffer.extend(flat.select(*BUFFER_KEYS))
            n = flat.numel()
            self._lam_frames = self.phase_frames
            self.frames += n
            self.phase_frames += n
            tu = time.perf_counter()
            t_collect += tu - tc
            if self.frames >= self.cfg.init_random_frames and len(self.buffer) > 0:
                if self.cfg.updates_per_batch is not None:
                    k = self.cfg.updates_per_batch
                else:
                    self._utd_acc += self.cfg.utd_ratio * n
                    k = int(self._utd_acc)
                    self._utd_acc -= k
                # The buffer does not change during these k updates: draw their batches at once.
                for i in range(0, k, _PREFETCH):
                    for batch in self.sample_batches(min(_PREFETCH, k - i)):
                        out = self.update(batch)
                        for key, v in out.items():
                            sums[key] = sums.get(key, 0.0) + v
                            counts[key] = counts.get(key, 0) + 1
            t_update += time.perf_counter() - tu
            if should_stop is not None and should_stop():
                break
        elapsed = time.perf_counter() - t0
        self.timings["collect"] += t_collect
        self.timings["update"] += t_update
        du, df = self.updates - start_updates, self.frames - start_frames
        # Means over the updates that reported each key (a skipped update reports no loss).
        metrics = {k: float(v) / counts[k] for k, v in sums.items()}
        if "skipped_updates" in metrics:
            metrics["skipped_updates"] = float(sums["skipped_updates"])
        metrics.update(
            lam=self.lam,
            frames=df,
            updates=du,
            fps=df / elapsed if elapsed > 0 else 0.0,
            ups=du / t_update if t_update > 0 else 0.0,
            collect_s=t_collect,
            update_s=t_update,
        )
        if ep_returns:
            metrics["episode_return"] = float(torch.cat(ep_returns).float().mean())
        return metrics

    @torch.no_grad()
    def act(self, obs: Tensor, deterministic: bool = True) -> Tensor:
        """Actions for observations ``[..., obs_dim]`` (the mean action when deterministic)."""
        td = TensorDict({"observation": obs.to(self.device)}, batch_size=obs.shape[:-1])
        et = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        with set_exploration_type(et):
            return self.actor(td)["action"]

    def evaluate(self, episodes: int | None = None) -> dict[str, float]:
        """Mean undiscounted return of ``episodes`` deterministic episodes (default
        ``eval_episodes``), with success and reach rates on a goal env
        (:func:`~.evaluation.evaluate_learner`)."""
        return evaluate_learner(self, self.cfg.eval_episodes if episodes is None else episodes)

    def value(self, obs: Tensor) -> Tensor:
        """V(s) = min_i Q_i(s, mu(s)) with the mean action mu (the ``prev_critic`` heuristic)."""
        with torch.no_grad():
            a = self.act(obs, deterministic=True)
            return self.backend.critic_value(obs, a).min(0)[0]

    def configure(self, target) -> Tensor:
        """Move the target of the training and evaluation envs, in place.

        Weights, optimizers and the replay buffer persist (warm start). The
        training env is reset so the new target applies at once; the HuRL
        schedule restarts when ``hurl.reset_on_configure``; the ``prev_critic``
        heuristic takes a frozen snapshot of the current critic and actor (once
        any update has been made).
        Returns the realized targets of the training env ``[num_envs, d]``.
        """
        if self._set_targets is None:
            self._set_targets = reacher_set_targets
        t, d = torch.as_tensor(target, dtype=torch.float32), self.config_dim
        if t.shape[-1:] != (d,) or t.ndim > 2 or not torch.isfinite(t).all():
            raise ValueError(f"target: must be finite with shape ({d},) or (n, {d}), got {target!r}")
        n_train = self.cfg.num_envs
        train_t = t.expand(n_train, d) if t.ndim == 1 else t
        if train_t.shape[0] != n_train:
            raise ValueError(f"target: needs {n_train} rows (num_envs), got {tuple(t.shape)}")
        eval_t = (t if t.ndim == 1 else t[:1]).reshape(-1, d).expand(self.eval_num_envs, d)
        if self.cfg.hurl.enabled and self.cfg.hurl.heuristic == "prev_critic" \
                and self._custom_heuristic is None and self.updates > 0:
            self._prev_critic.snapshot(hurl_mod.frozen_policy_value(
                self.actor_net, self.backend, self.action_spec, self.device))
        realized = self._set_targets(self.env, train_t.clone())
        self._set_targets(self.eval_env, eval_t.clone())
        if self._collector is not None:
            self._collector.reset()
        if self.cfg.hurl.reset_on_configure:
            self.phase_frames = 0
            self._lam_frames = 0
        self.num_configures += 1
        self.targets = train_t.clone()
        return realized if isinstance(realized, Tensor) else train_t.clone()

    # ------------------------------------------------------------ checkpoints

    def state_dict(self, include_buffer: bool = False) -> dict[str, Any]:
        """Everything needed to resume exactly.

        Holds: config, actor, critics and target critics and log-alpha with the
        optimizers (inside ``backend``), counters, RNG states, the prev-critic
        snapshot flag and, with ``include_buffer``, the replay buffer. The envs'
        physical state is not included: training resumes from fresh episodes.
        """
        sd = {
            "config": self.cfg.to_dict(),
            "backend_name": self.backend.name,
            "actor": self.actor_net.state_dict(),
            "backend": self.backend.state_dict(),
            "counters": {"frames": self.frames, "updates": self.updates,
                         "phase_frames": self.phase_frames, "lam_frames": self._lam_frames,
                         "num_configures": self.num_configures, "utd_acc": self._utd_acc},
            "targets": self.targets,
            "rng": rng_state(),
        }
        if include_buffer:
            sd["buffer"] = self.buffer.state_dict()
        return sd

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        """Restore a ``state_dict``; the buffer too when the dict holds one."""
        if sd.get("backend_name") != self.backend.name:
            raise ValueError(
                f"backend_name: checkpoint has {sd.get('backend_name')!r}, "
                f"this learner {self.backend.name!r}"
            )
        self.actor_net.load_state_dict(sd["actor"])
        self.backend.load_state_dict(sd["backend"])
        c = sd["counters"]
        self.frames, self.updates = int(c["frames"]), int(c["updates"])
        self.phase_frames, self.num_configures = int(c["phase_frames"]), int(c["num_configures"])
        self._utd_acc = float(c["utd_acc"])
        self._lam_frames = int(c.get("lam_frames", self.phase_frames))
        if "buffer" in sd:
            self.buffer.load_state_dict(sd["buffer"])
        if sd.get("targets") is not None and self._set_targets is not None:
            self.configure_quiet(sd["targets"])
        set_rng_state(sd["rng"])
        # The collector restarts (fresh episodes) with the remaining warm-up.
        self._collector = None
        self._iter = None

    def configure_quiet(self, targets: Tensor) -> None:
        """Set targets without counting a configuration or touching HuRL state (resume)."""
        t = torch.as_tensor(targets, dtype=torch.float32)
        self._set_targets(self.env, t.clone())
        self._set_targets(self.eval_env, t[:1].expand(self.eval_num_envs, self.config_dim).clone())
        self.targets = t.clone()

    def save(self, path: str, include_buffer: bool = False) -> None:
        """Write ``state_dict`` atomically to ``path``."""
        save_checkpoint(self.state_dict(include_buffer=include_buffer), path)

    def load(self, path: str) -> None:
        """Load a checkpoint written by ``save``."""
        self.load_state_dict(load_checkpoint(path, map_location=self.device))

    def close(self) -> None:
        """Shut the collector and close both envs."""
        if self._collector is not None:
            self._collector.shutdown()
            self._collector = None
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()
