"""The PPO configurator: a TanhNormal policy over target shifts and a value net (TorchRL).

It knows nothing of the inner learner: it sees observations (the realized
target and optional features) and rewards, and returns shifts (dx, dy) bounded
by ``max_shift``.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from .. import _validate as v
from .config import PPOConfig


class _LocScale(nn.Module):
    """loc from an MLP, scale from a learned log std, capped at ``log_std_cap`` (the
    exploration schedule's; 2 when there is none). The log std is one parameter per action
    dimension, or with ``state_std`` a second head of the MLP around ``init_log_std``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden, init_log_std: float,
                 state_std: bool = False):
        super().__init__()
        self.act_dim, self.state_std = act_dim, state_std
        self.net = MLP(in_features=obs_dim, out_features=act_dim * (2 if state_std else 1),
                       num_cells=list(hidden), activation_class=nn.Tanh)
        if state_std:
            last = self.net[-1]
            with torch.no_grad():  # the std head starts at init_log_std in every state
                last.weight[act_dim:].zero_()
                last.bias[act_dim:].zero_()
            self.register_buffer("log_std_offset", torch.tensor(float(init_log_std)))
        else:
            self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.register_buffer("log_std_cap", torch.tensor(2.0))  # in the state dict: resumes

    def log_std_of(self, out: torch.Tensor | None = None) -> torch.Tensor:
        raw = (self.log_std_offset + out[..., self.act_dim:]) if self.state_std else self.log_std
        return torch.minimum(raw.clamp(-10.0, 2.0), self.log_std_cap)

    def forward(self, obs):
        out = self.net(obs)
        loc = out[..., :self.act_dim]
        return loc, self.log_std_of(out).exp().expand_as(loc)


def grid_moves(act_dim: int) -> torch.Tensor:
    """The 3^d moves ``{-1, 0, 1}^d`` ``[3^d, d]``, in units of ``max_shift`` (move
    (3^d - 1) / 2 is 0: staying put)."""
    if act_dim > 4:
        raise ValueError(f"ppo.action: grid has 3^d moves and takes d <= 4, got d = {act_dim}")
    axes = [torch.tensor([-1.0, 0.0, 1.0])] * act_dim
    return torch.cartesian_prod(*axes).reshape(-1, act_dim)


class _MoveToShift(nn.Module):
    def __init__(self, moves: torch.Tensor, high):
        super().__init__()
        # not in the state dict: the shifts follow upper.max_shift, which a resume keeps
        self.register_buffer("shifts", moves * torch.as_tensor(high, dtype=torch.float32).cpu(),
                             persistent=False)

    def forward(self, move):
        return self.shifts[move]


def _grid_policy(obs_dim: int, act_dim: int, hidden, high, stay_prob: float | None = None):
    """A categorical over the 3^d grid moves (``move``), then the shift it stands for
    (``action``). With ``stay_prob`` the head starts near constant: staying put (the
    middle move) with that probability, the others evenly."""
    moves = grid_moves(act_dim)
    net = MLP(in_features=obs_dim, out_features=len(moves), num_cells=list(hidden),
              activation_class=nn.Tanh)
    if stay_prob is not None:
        n, last = len(moves), net[-1]
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.zero_()
            last.bias[(n - 1) // 2] = math.log(stay_prob * (n - 1) / (1.0 - stay_prob))
    logits = TensorDictModule(net, in_keys=["observation"], out_keys=["logits"])
    actor = ProbabilisticActor(logits, in_keys=["logits"], out_keys=["move"],
                               distribution_class=torch.distributions.Categorical,
                               return_log_prob=True, log_prob_key="action_log_prob")
    return TensorDictSequential(actor, TensorDictModule(_MoveToShift(moves, high),
                                                        in_keys=["move"], out_keys=["action"]))


class PPOConfigurator:
    """Upper-level learner: PPO (ClipPPOLoss + GAE) over shifts in [-max_shift, max_shift]^d.

    Args:
        obs_dim: size of the ``observation`` entry.
        max_shift: bound of each shift component (a number, or ``act_dim`` of them).
        cfg: PPO hyper-parameters.
        upper_discount: the seed's upper discount lambda (GAE's gamma).
        device: torch device of the networks.
        act_dim: d, the configuration's dimensions (2 on Reacher: (dx, dy)).

    A batch for :meth:`update` is a TensorDict ``[lanes, K]`` (time last) with
    ``observation``, ``action``, ``action_log_prob`` and ``next`` holding
    ``observation``, ``reward`` ``[..., 1]``, ``done`` and ``terminated``.
    """

    def __init__(self, obs_dim: int, max_shift, cfg: PPOConfig | None = None,
                 upper_discount: float = 0.9, device: str | torch.device = "cpu",
                 act_dim: int = 2):
        self.cfg = cfg = cfg or PPOConfig()
        obs_dim = v.integer("obs_dim", obs_dim, 1)
        self.act_dim = act_dim = v.integer("act_dim", act_dim, 1)
        if isinstance(max_shift, int | float):
            self.max_shift = v.real("max_shift", max_shift, low=0.0, low_open=True)
            low, high = -self.max_shift, self.max_shift
        else:  # one bound per dimension
            ms = [v.real(f"max_shift[{i}]", x, low=0.0, low_open=True)
                  for i, x in enumerate(torch.as_tensor(max_shift).reshape(-1).tolist())]
            if len(ms) != act_dim:
                raise ValueError(f"max_shift: needs {act_dim} entries (act_dim), got {len(ms)}")
            self.max_shift = torch.tensor(ms, dtype=torch.float32, device=device)
            low, high = -self.max_shift, self.max_shift
        self.upper_discount = v.real("upper_discount", upper_discount, low=0.0, high=1.0,
                                     high_open=True)
        self.device = torch.device(device)
        if cfg.action == "grid":
            self.policy = _grid_policy(obs_dim, act_dim, cfg.hidden, high,
                                       cfg.grid_stay_prob).to(self.device)
            actor = self.policy[0]  # the categorical; the second module maps moves to shifts
        else:
            body = TensorDictModule(_LocScale(obs_dim, act_dim, cfg.hidden, cfg.init_log_std,
                                               cfg.state_std),
                                    in_keys=["observation"], out_keys=["loc", "scale"])
            self.policy = actor = ProbabilisticActor(
                body, in_keys=["loc", "scale"], out_keys=["action"],
                distribution_class=TanhNormal, distribution_kwargs={"low": low, "high": high},
                return_log_prob=True,
            ).to(self.device)
        self.value = ValueOperator(
            MLP(in_features=obs_dim, out_features=1, num_cells=list(cfg.hidden),
                activation_class=nn.Tanh),
            in_keys=["observation"],
        ).to(self.device)
        self.loss = ClipPPOLoss(actor, self.value, clip_epsilon=cfg.clip_epsilon,
                                entropy_coeff=cfg.entropy_coeff, critic_coeff=cfg.critic_coeff,
                                normalize_advantage=cfg.normalize_advantage,
                                loss_critic_type="l2")
        if cfg.action == "grid":
            self.loss.set_keys(action="move", sample_log_prob="action_log_prob")
        self.advantage = GAE(gamma=self.upper_discount, lmbda=cfg.gae_lambda,
                             value_network=self.value, average_gae=False)
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr)
        self.updates = 0
        self._set_cap()

    @property
    def _loc_scale(self) -> _LocScale | None:
        return None if self.cfg.action == "grid" else self.policy.module[0].module

    def _set_cap(self) -> None:
        """The log-std cap after ``updates`` updates (``ppo.final_log_std``): linear from
        ``init_log_std`` to ``final_log_std`` over ``anneal_updates``."""
        cfg = self.cfg
        if cfg.final_log_std is None or self._loc_scale is None:
            return
        frac = min(1.0, self.updates / cfg.anneal_updates)
        cap = cfg.init_log_std + frac * (cfg.final_log_std - cfg.init_log_std)
        self._loc_scale.log_std_cap.fill_(cap)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        """Writes ``action`` and ``action_log_prob`` into ``td`` (sampled; when
        ``deterministic`` the tanh of the Gaussian mean, or the grid head's most probable
        move) and returns it; a ``td`` on another device is copied to the configurator's
        and the result back."""
        from tensordict.nn import InteractionType, set_interaction_type

        mode = InteractionType.DETERMINISTIC if deterministic else InteractionType.RANDOM
        back = td.device if td.device is not None else torch.device("cpu")
        if td.device != self.device:  # a td with no device holds the episode's CPU tensors
            td = td.to(self.device)
        with set_interaction_type(mode):
            td = self.policy(td)
        return td if back == self.device else td.to(back)

    # ---------------------------------------------------------------- learning
    def update(self, batch: TensorDictBase, generator: torch.Generator | None = None) -> dict:
        """One PPO update (``epochs`` passes of minibatches) over a ``[lanes, K]`` batch."""
        cfg = self.cfg
        batch = batch.to(self.device)
        with torch.no_grad():
            self.advantage(batch)
        flat = batch.reshape(-1)
        n = flat.shape[0]
        mb = min(cfg.minibatch_size, n)
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, generator=generator).to(self.device)
            for i in range(0, n - mb + 1, mb):
                sub = flat[perm[i:i + mb]]
                out = self.loss(sub)
                loss = out["loss_objective"] + out["loss_critic"] + out.get(
                    "loss_entropy", torch.zeros((), device=self.device))
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                gn = torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                self.optim.step()
                steps += 1
                for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                            "kl_approx", "clip_fraction"):
                    if key in out.keys():
                        sums[key] = sums.get(key, 0.0) + float(out[key].detach().mean())
                sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(gn)
        self.updates += 1
        self._set_cap()
        metrics = {k: s / max(1, steps) for k, s in sums.items()}
        metrics["advantage_mean"] = float(batch["advantage"].mean())
        metrics["value_target_mean"] = float(batch["value_target"].mean())
        ls = self._loc_scale
        if ls is not None:
            with torch.no_grad():  # over the batch's states when the std depends on them
                out = ls.net(flat["observation"]) if ls.state_std else None
                metrics["log_std"] = float(ls.log_std_of(out).mean())
        return metrics

    # ------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "value": self.value.state_dict(),
                "optim": self.optim.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        # a grid head's checkpoint of the first version kept its shifts: they are rebuilt
        policy = {k: val for k, val in state["policy"].items() if not k.endswith(".shifts")}
        cap = [k for k in self.policy.state_dict() if k.endswith("log_std_cap")]
        for k in cap:  # a checkpoint from before the schedule: no cap
            policy.setdefault(k, torch.tensor(2.0))
        self.policy.load_state_dict(policy)
        self.value.load_state_dict(state["value"])
        self.optim.load_state_dict(state["optim"])
        self.updates = int(state["updates"])
