"""The inner (lower-level) SAC learner on TorchRL parts.

``SACLearner`` owns a training env (a ``torchrl.collectors.Collector`` over
it), an evaluation env, a ``TensorDictReplayBuffer`` on a
``LazyTensorStorage``, a TanhNormal actor and two critics with target copies.
Its update path is chosen by ``SACConfig.backend``:

* ``torchrl``: TorchRL's ``SACLoss`` (TD(0) value estimator) + ``SoftUpdate``,
  three Adam optimizers. The reference.
* ``fused``: the same losses written out on both critics in one batched
  weight tensor (``BatchedQ``, ``baddbmm``), one fused Adam over all
  parameters and a ``torch._foreach_lerp_`` Polyak step. Same math, same
  random stream; ``tests/test_inner_sac.py`` checks losses and gradients agree.

``configure(target)`` moves the target of both envs in place; replay buffer
and weights persist, which is the point of warm starting across configurations.
HuRL (``SACConfig.hurl``) reshapes each sampled batch, never the buffer.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from ..checkpoint import load_checkpoint, save_atomic
from ..guards import NonFiniteError
from ..seeding import rng_state, seed_everything, set_rng_state
from . import hurl as hurl_mod
from .config import SACConfig
from .networks import BatchedQ, make_actor, make_actor_net, make_qvalue, sample_tanh_normal

#: Keys a transition keeps in the replay buffer (the rest of a collector batch is dropped).
BUFFER_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "terminated"),
    ("next", "done"),
)

#: Most batches drawn by one replay ``sample`` call (bounds the memory of a prefetch).
_PREFETCH = 64

EnvFactory = Callable[..., EnvBase]
"""``make_env(num_envs=..., seed=...) -> EnvBase`` (a batched TorchRL env)."""


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when present, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def reacher_env_factory(reacher_cfg=None, *, target=None) -> EnvFactory:
    """``make_env(num_envs, seed)`` over ``bilevel_torchrl.envs.make_reacher_env``."""
    from bilevel_torchrl.envs import make_reacher_env

    def make_env(num_envs: int, seed: int) -> EnvBase:
        return make_reacher_env(reacher_cfg, target=target, seed=seed, num_envs=num_envs)

    return make_env


# ---------------------------------------------------------------- update paths


def _finite_or_skip(total: Tensor, out: dict, policy: str) -> bool:
    """True when the update may go on; False to skip it (``nonfinite="skip"``); else raise."""
    if bool(torch.isfinite(total)):
        return True
    if policy == "skip":
        return False
    vals = {k: float(v) for k, v in out.items()}
    raise NonFiniteError(f"SAC update: non-finite loss {vals} (sac.nonfinite=skip skips such "
                         f"batches instead)")


class TorchRLBackend:
    """Reference update: ``SACLoss`` + ``SoftUpdate`` + three Adam optimizers."""

    name = "torchrl"

    def __init__(self, cfg: SACConfig, actor, qvalue, action_spec, device):
        self.cfg = cfg
        self.loss = SACLoss(
            actor,
            qvalue,
            num_qvalue_nets=2,
            loss_function=cfg.loss_function,
            alpha_init=cfg.alpha_init,
            fixed_alpha=cfg.fixed_alpha,
            target_entropy=cfg.target_entropy,
            action_spec=action_spec,
            delay_qvalue=True,
        ).to(device)
        self.loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=cfg.tau)
        self.actor_opt = torch.optim.Adam(self.loss.actor_network_params.values(True, True),
                                          lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.loss.qvalue_network_params.values(True, True),
                                           lr=cfg.critic_lr)
        self.alpha_opt = torch.optim.Adam([self.loss.log_alpha], lr=cfg.alpha_lr)
        self.optimizers = {"actor": self.actor_opt, "critic": self.critic_opt,
                           "alpha": self.alpha_opt}

    def set_gamma(self, gamma: float) -> None:
        """Discount of the TD target (HuRL's lam * gamma); an in-place buffer update."""
        self.loss.value_estimator.gamma.fill_(gamma)

    def losses(self, batch: TensorDictBase) -> dict[str, Tensor]:
        """The three losses on ``batch`` (with graphs), plus alpha and entropy."""
        out = self.loss(batch)
        return {k: out[k] for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha",
                                    "entropy")}

    def step(self, total: Tensor) -> None:
        """One gradient step of critics, actor and temperature on ``total``, then Polyak."""
        # Actor loss reads detached critic params, critic loss reads no actor
        # graph: one backward of the sum gives each its own gradient.
        total.backward()
        for opt in self.optimizers.values():
            opt.step()
            opt.zero_grad(set_to_none=True)
        self.target_updater.step()

    @property
    def log_alpha(self) -> Tensor:
        return self.loss.log_alpha

    def critic_value(self, obs: Tensor, action: Tensor, target: bool = False) -> Tensor:
        """Q values ``[2, B]`` of the online (or target) critics."""
        params = (self.loss.target_qvalue_network_params if target
                  else self.loss.qvalue_network_params)
        td = TensorDict({"observation": obs, "action": action}, batch_size=obs.shape[:1])
        out = self.loss._vmap_qnetworkN0(td, params)
        return out["state_action_value"].squeeze(-1)

    def state_dict(self) -> dict[str, Any]:
        return {
            "loss": self.loss.state_dict(),
            "optim": {k: o.state_dict() for k, o in self.optimizers.items()},
        }

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.loss.load_state_dict(sd["loss"])
        for k, o in self.optimizers.items():
            o.load_state_dict(sd["optim"][k])


class FusedBackend:
    """Fused update: batched critics (``baddbmm``), one fused Adam, foreach Polyak.

    The losses are those of ``SACLoss`` (v2, TD(0)), computed in the same order
    so that the random stream is consumed alike: next-state actions for the
    target first, then current-state actions for the actor.
    """

    name = "fused"

    def __init__(self, cfg: SACConfig, actor_net, obs_dim, act_dim, action_spec, device):
        self.cfg = cfg
        self.actor_net = actor_net
        self.critic = BatchedQ(obs_dim + act_dim, cfg.critic_hidden, cfg.activation, 2, device)
        self.critic_target = BatchedQ(obs_dim + act_dim, cfg.critic_hidden, cfg.activation, 2,
                                      device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.low = action_spec.space.low.to(device)
        self.high = action_spec.space.high.to(device)
        self._log_alpha = torch.nn.Parameter(
            torch.tensor(math.log(cfg.alpha_init), device=device),
            requires_grad=not cfg.fixed_alpha,
        )
        te = cfg.target_entropy
        self.target_entropy = float(-act_dim if te == "auto" else te)
        self.gamma = torch.tensor(cfg.gamma, device=device)
        groups = [
            {"params": list(actor_net.parameters()), "lr": cfg.actor_lr},
            {"params": self.critic.flat_params(), "lr": cfg.critic_lr},
        ]
        if not cfg.fixed_alpha:
            groups.append({"params": [self._log_alpha], "lr": cfg.alpha_lr})
        kwargs = {}
        if _fused_adam_ok(device):
            kwargs["fused"] = True
        self.opt = torch.optim.Adam(groups, **kwargs)
        self.optimizers = {"all": self.opt}
        self._online = self.critic.flat_params()
        self._target = self.critic_target.flat_params()
        self.loss_fn = cfg.loss_function

    def set_gamma(self, gamma: float) -> None:
        self.gamma.fill_(gamma)

    @property
    def log_alpha(self) -> Tensor:
        return self._log_alpha

    def _dist(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        return self.actor_net(obs)

    def losses(self, batch: TensorDictBase) -> dict[str, Tensor]:
        obs = batch.get("observation")
        act = batch.get("action")
        nobs = batch.get(("next", "observation"))
        rew = batch.get(("next", "reward")).reshape(-1)
        term = batch.get(("next", "terminated")).reshape(-1)
        alpha = self._log_alpha.detach().exp()
        with torch.no_grad():
            nloc, nscale = self._dist(nobs)
            na, nlogp = sample_tanh_normal(nloc, nscale, self.low, self.high)
            qt = self.critic_target(nobs, na)
            v_next = (qt - alpha * nlogp).min(0)[0]
            target = rew + self.gamma * (~term).to(rew.dtype) * v_next
        q = self.critic(obs, act)
        loss_q = _distance(q, target.expand_as(q), self.loss_fn).sum(0).mean()
        loc, scale = self._dist(obs)
        a, logp = sample_tanh_normal(loc, scale, self.low, self.high)
        detached = [p.detach() for p in self._online]
        q_pi = self.critic(obs, a, detached).min(0)[0]
        loss_actor = (alpha * logp - q_pi).mean()
        loss_alpha = (-self._log_alpha * (logp.detach() + self.target_entropy)).mean()
        return {"loss_qvalue": loss_q, "loss_actor": loss_actor, "loss_alpha": loss_alpha,
                "alpha": alpha, "entropy": -logp.detach().mean()}

    def step(self, total: Tensor) -> None:
        """One fused-Adam step on ``total``, then the foreach Polyak step."""
        total.backward()
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)
        with torch.no_grad():
            torch._foreach_lerp_(self._target, self._online, self.cfg.tau)

    def critic_value(self, obs: Tensor, action: Tensor, target: bool = False) -> Tensor:
        net = self.critic_target if target else self.critic
        return net(obs, action)

    def state_dict(self) -> dict[str, Any]:
        return {
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self._log_alpha.detach().clone(),
            "optim": {"all": self.opt.state_dict()},
        }

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.critic.load_state_dict(sd["critic"])
        self.critic_target.load_state_dict(sd["critic_target"])
        with torch.no_grad():
            self._log_alpha.copy_(sd["log_alpha"])
        self.opt.load_state_dict(sd["optim"]["all"])


def _fused_adam_ok(device: torch.device) -> bool:
    """Fused Adam exists for CUDA and, since torch 2.4, for CPU."""
    try:
        p = torch.nn.Parameter(torch.zeros(1, device=device))
        torch.optim.Adam([p], fused=True)
        return True
    except (RuntimeError, TypeError, ValueError):
        return False


def _distance(a: Tensor, b: Tensor, kind: str) -> Tensor:
    if kind == "l2":
        return torch.nn.functional.mse_loss(a, b, reduction="none")
    if kind == "l1":
        return torch.nn.functional.l1_loss(a, b, reduction="none")
    return torch.nn.functional.smooth_l1_loss(a, b, reduction="none")


# --------------------------------------------------------------------- learner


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
            ``configure``; ``bilevel_torchrl.envs.set_targets`` when None.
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
        if cfg.backend == "torchrl":
            qvalue = make_qvalue(self.obs_dim, self.act_dim, cfg.critic_hidden, cfg.activation,
                                 self.device)
            self.backend: TorchRLBackend | FusedBackend = TorchRLBackend(
                cfg, self.actor, qvalue, single_spec, self.device)
        else:
            self.backend = FusedBackend(cfg, self.actor_net, self.obs_dim, self.act_dim,
                                        single_spec, self.device)
        # No default batch size: ``sample_batches`` draws several batches in one call.
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size, device=self.device),
            sampler=RandomSampler(),
        )
        self._custom_heuristic = heuristic
        self._prev_critic = hurl_mod.PrevCriticHeuristic()
        self.heuristic = self._make_heuristic()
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

    @classmethod
    def for_gym(cls, cfg: SACConfig, env_id: str, *, max_episode_steps: int | None = None,
                heuristic: hurl_mod.Heuristic | None = None, space=None,
                config=None) -> SACLearner:
        """A learner on any gymnasium env with flat Box spaces (``Hopper-v5``, ...).

        The env id is checked before anything is built. Without a ``space`` there is
        nothing to configure (``configure`` raises); with one (``envs.ConfigSpace``),
        ``configure`` sets its parameters (``[d]`` or ``[num_envs, d]``) in place, and
        ``config`` is the one the envs start from (None: the model's own values). There is
        no goal, so ``evaluate`` reports the return only.
        """
        from bilevel_torchrl.envs import check_env_id, make_gym_env

        spec = check_env_id(env_id)
        steps = max_episode_steps or spec.max_episode_steps
        if not steps:
            raise ValueError(f"env.max_episode_steps: {env_id!r} registers no time limit; "
                             f"set one")
        dev = str(resolve_device(cfg.device))

        def make_env(num_envs: int, seed: int) -> EnvBase:
            return make_gym_env(env_id, num_envs=num_envs, seed=seed, max_episode_steps=steps,
                                device=dev, space=space, config=config)

        def no_targets(env, targets):
            raise ValueError(f"configure: {env_id} has no target to configure (only the "
                             f"ConfigurableReacher has; give a configuration space)")

        if space is None:
            return cls(cfg, make_env, set_targets=no_targets, max_episode_steps=int(steps),
                       heuristic=heuristic, distance_fn=None)
        from bilevel_torchrl.envs import set_env_config

        return cls(cfg, make_env, set_targets=set_env_config, max_episode_steps=int(steps),
                   heuristic=heuristic, distance_fn=None, targets=config, config_dim=space.dim)

    @classmethod
    def from_env_config(cls, cfg: SACConfig, env_cfg, *,
                        heuristic: hurl_mod.Heuristic | None = None,
                        reacher_cfg=None) -> SACLearner:
        """The one builder of the inner learner, for stand-alone runs (scripts/train_sac.py)
        and for the lane groups of bi-level runs: ``env_cfg`` is an ``InnerEnvConfig``
        (``id: null``, the ConfigurableReacher, or a gymnasium id, with ``space`` a
        configurable one). ``reacher_cfg`` (a bi-level run's ``reacher`` section) replaces
        the Reacher settings of ``env_cfg`` when given."""
        from bilevel_torchrl.envs import ReacherConfig

        if env_cfg.is_reacher:
            if reacher_cfg is not None:
                return cls.for_reacher(cfg, dataclasses.replace(reacher_cfg, num_envs=cfg.num_envs),
                                       heuristic=heuristic)
            kw = {} if env_cfg.max_episode_steps is None else \
                {"max_episode_steps": env_cfg.max_episode_steps}
            rc = ReacherConfig(sparse=env_cfg.sparse, success_radius=env_cfg.success_radius,
                               num_envs=cfg.num_envs, **kw)
            target = None if env_cfg.target is None else list(env_cfg.target)
            return cls.for_reacher(cfg, rc, target=target, heuristic=heuristic)
        space = None
        if env_cfg.space is not None:
            from bilevel_torchrl.envs.config_space import make_space

            space = make_space(env_cfg.space, env_cfg.id)
        return cls.for_gym(cfg, env_cfg.id, max_episode_steps=env_cfg.max_episode_steps,
                           heuristic=heuristic, space=space,
                           config=None if env_cfg.config is None else list(env_cfg.config))

    @classmethod
    def for_reacher(cls, cfg: SACConfig, reacher_cfg=None, *, target=None,
                    heuristic: hurl_mod.Heuristic | None = None) -> SACLearner:
        """A learner on ConfigurableReacher (``bilevel_torchrl.envs``), ``target`` None = random."""
        from bilevel_torchrl.envs import ReacherConfig, set_targets

        rc = ReacherConfig() if reacher_cfg is None else reacher_cfg
        # Env outputs on the learner's device, so rollouts need no copies of their own.
        rc = dataclasses.replace(rc, device=str(resolve_device(cfg.device)))
        return cls(cfg, reacher_env_factory(rc, target=target), set_targets=set_targets,
                   max_episode_steps=rc.max_episode_steps, success_radius=rc.success_radius,
                   heuristic=heuristic, targets=target)

    # ----------------------------------------------------------------- helpers

    def _make_heuristic(self) -> hurl_mod.Heuristic:
        h = self.cfg.hurl
        if self._custom_heuristic is not None:
            return self._custom_heuristic
        if h.heuristic == "zero":
            return hurl_mod.zero_heuristic
        if h.heuristic == "distance":
            return hurl_mod.make_distance_heuristic(self.success_radius, h.distance_scale)
        if h.heuristic == "mc":
            if not h.mc_path or not h.enabled:  # disabled HuRL ignores mc_path: nothing to fit
                return hurl_mod.zero_heuristic
            return hurl_mod.fit_mc_heuristic(h, self.obs_dim, self.device, self.cfg.seed,
                                             gamma=self.cfg.gamma)
        return self._prev_critic

    def _ensure_collector(self) -> None:
        if self._collector is not None:
            return
        # After a resume, the random warm-up already done is not repeated.
        random_left = max(0, self.cfg.init_random_frames - self.frames)
        if random_left:
            random_left = -(-random_left // self.cfg.frames_per_batch) * self.cfg.frames_per_batch
        self._collector = Collector(
            self.env,
            self.actor,
            frames_per_batch=self.cfg.frames_per_batch,
            total_frames=-1,
            init_random_frames=random_left or None,
            policy_device=self.device,
            env_device=self.env.device,
            storing_device=self.device,
            exploration_type=ExplorationType.RANDOM,
        )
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
        if not _finite_or_skip(total, out, self.cfg.nonfinite):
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

    @torch.no_grad()
    def evaluate(self, episodes: int | None = None) -> dict[str, float]:
        """Mean undiscounted return of ``episodes`` deterministic episodes.

        Also ``success_rate`` (fingertip within ``success_radius`` of the target
        at the episode's last step, the sparse-Reacher criterion) and
        ``reach_rate`` (within it at any step), unless the learner has no
        ``distance_fn``; and ``length``, the mean episode length. An episode ends at
        its first ``done`` or after ``max_episode_steps``. Uses the evaluation env, so
        the training env's episodes are not cut.
        """
        episodes = self.cfg.eval_episodes if episodes is None else episodes
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes: must be an int >= 1, got {episodes!r}")
        rets, succ, reach, lengths = [], [], [], []
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            while sum(r.numel() for r in rets) < episodes:
                td = self.eval_env.rollout(self.max_episode_steps, self.actor,
                                           break_when_any_done=False)
                if td.ndim == 1:
                    td = td.unsqueeze(0)
                reward = td.get(("next", "reward")).squeeze(-1).float()
                done = td.get(("next", "done")).squeeze(-1)
                # Only the first episode of each sub-env counts: mask what follows its end.
                before = (done.long().cumsum(-1) - done.long()) == 0
                rets.append((reward * before).sum(-1))
                lengths.append(before.sum(-1).float())
                if self.distance_fn is None:
                    continue
                dist = self.distance_fn(td.get(("next", "observation")))
                ok = dist <= self.success_radius
                last = torch.where(done.any(-1), done.float().argmax(-1),
                                   torch.full_like(done[:, 0], done.shape[-1] - 1,
                                                   dtype=torch.long))
                succ.append(ok.gather(-1, last.unsqueeze(-1)).squeeze(-1))
                reach.append((ok & before).any(-1))
        r = torch.cat(rets)[:episodes]
        out = {
            "return": float(r.mean()),
            "return_std": float(r.std()) if r.numel() > 1 else 0.0,
            "length": float(torch.cat(lengths)[:episodes].mean()),
            "episodes": int(r.numel()),
        }
        if succ:
            out["success_rate"] = float(torch.cat(succ)[:episodes].float().mean())
            out["reach_rate"] = float(torch.cat(reach)[:episodes].float().mean())
        return out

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
            from bilevel_torchrl.envs import set_targets

            self._set_targets = set_targets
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
            self._prev_critic.snapshot(self._frozen_value_fn())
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

    def _frozen_value_fn(self) -> hurl_mod.Heuristic:
        actor_net = hurl_mod.frozen_copy(self.actor_net)
        low = self.action_spec.space.low.reshape(-1, self.act_dim)[0].to(self.device)
        high = self.action_spec.space.high.reshape(-1, self.act_dim)[0].to(self.device)
        if isinstance(self.backend, FusedBackend):
            critic = hurl_mod.frozen_copy(self.backend.critic)

            def q(o, a):
                return critic(o, a)
        else:
            params = self.backend.loss.qvalue_network_params.detach().clone()
            vm = self.backend.loss._vmap_qnetworkN0

            def q(o, a):
                td = TensorDict({"observation": o, "action": a}, batch_size=o.shape[:1])
                return vm(td, params)["state_action_value"].squeeze(-1)

        def v(obs: Tensor) -> Tensor:
            shape = obs.shape[:-1]
            o = obs.reshape(-1, obs.shape[-1])
            loc, _ = actor_net(o)
            a = (high + low) / 2 + (high - low) / 2 * torch.tanh(loc)
            return q(o, a).min(0)[0].reshape(shape)

        return v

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
        save_atomic(self.state_dict(include_buffer=include_buffer), path)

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
