"""The SAC learner's two update paths (``SACConfig.backend``), same math:

* :class:`TorchRLBackend`: TorchRL's ``SACLoss`` (TD(0) value estimator) + ``SoftUpdate``,
  three Adam optimizers. The reference.
* :class:`FusedBackend`: the same losses written out on both critics in one batched weight
  tensor (``BatchedQ``, ``baddbmm``), one fused Adam over all parameters and a
  ``torch._foreach_lerp_`` Polyak step; the random stream is consumed alike
  (``tests/test_inner_sac.py`` checks that losses and gradients agree).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from ..guards import NonFiniteError
from .config import SACConfig
from .hurl import frozen_copy
from .networks import BatchedQ, make_qvalue, sample_tanh_normal


def finite_or_skip(total: Tensor, out: dict, policy: str) -> bool:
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

    def frozen_q(self):
        """``q(obs, action) -> [2, B]`` of a frozen copy of the online critics (the
        ``prev_critic`` heuristic's snapshot)."""
        params = self.loss.qvalue_network_params.detach().clone()
        vm = self.loss._vmap_qnetworkN0

        def q(o, a):
            td = TensorDict({"observation": o, "action": a}, batch_size=o.shape[:1])
            return vm(td, params)["state_action_value"].squeeze(-1)

        return q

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

    def frozen_q(self):
        """``q(obs, action) -> [2, B]`` of a frozen copy of the online critics."""
        return frozen_copy(self.critic)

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


def make_backend(cfg: SACConfig, actor, actor_net, obs_dim: int, act_dim: int, action_spec,
                 device) -> TorchRLBackend | FusedBackend:
    """The update path ``cfg.backend`` names, over the learner's actor."""
    if cfg.backend == "torchrl":
        qvalue = make_qvalue(obs_dim, act_dim, cfg.critic_hidden, cfg.activation, device)
        return TorchRLBackend(cfg, actor, qvalue, action_spec, device)
    return FusedBackend(cfg, actor_net, obs_dim, act_dim, action_spec, device)
