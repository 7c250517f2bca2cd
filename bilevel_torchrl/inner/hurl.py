"""Heuristic-guided RL (HuRL, seed ``001``): reshaping, lam schedules, heuristics.

The reshaped MDP has reward ``r~(s, a) = r(s, a) + (1 - lam) * gamma * E[h(s')]``
and discount ``lam * gamma``. With ``lam = 1`` it is the original MDP; with
``lam = 0`` the agent is myopic and trusts the heuristic ``h`` completely.
The learner applies ``reshape_batch`` to each sampled batch, so the replay
buffer holds raw rewards and ``lam`` can follow a schedule.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from ..checkpoint import load_data
from .config import HuRLConfig

Heuristic = Callable[[Tensor], Tensor]
"""h: observations ``[..., obs_dim]`` -> values ``[...]`` (no gradient needed)."""


# ----------------------------------------------------------------- reshaping


def reshape_reward(
    reward: Tensor, h_next: Tensor, terminated: Tensor, lam: float, gamma: float
) -> Tensor:
    """``r + (1 - lam) * gamma * h(s') * (1 - terminated)``, shapes broadcast."""
    return reward + (1.0 - lam) * gamma * h_next * (~terminated.bool()).to(reward.dtype)


def reshape_batch(
    batch: TensorDictBase, heuristic: Heuristic, lam: float, gamma: float
) -> TensorDictBase:
    """Replace ``("next", "reward")`` of ``batch`` (in place) by the reshaped reward.

    Returns ``batch``. ``lam == 1`` leaves the batch untouched (plain SAC), so
    the heuristic is not even evaluated. The discount ``lam * gamma`` is the
    caller's to set (it lives in the loss's value estimator).
    """
    if lam == 1.0:
        return batch
    reward = batch.get(("next", "reward"))
    with torch.no_grad():
        h = heuristic(batch.get(("next", "observation"))).reshape(reward.shape)
    term = batch.get(("next", "terminated")).reshape(reward.shape)
    batch.set(("next", "reward"), reshape_reward(reward, h.to(reward.dtype), term, lam, gamma))
    return batch


# ----------------------------------------------------------------- schedules


def lam_schedule(
    n: int,
    *,
    kind: str,
    lam0: float,
    alpha: float,
    num_iters: int,
    tanh_constant: str = "arctanh",
) -> float:
    """lam_n for iteration ``n >= 1`` (the seed counts n = 1, ..., N); always in [lam0, 1].

    With ``T = alpha * N - 1`` (the iteration, counted from 0, where the schedule ends):

    * ``constant``: lam0.
    * ``tanh`` (the seed): ``lam0 + (1 - lam0) c_w tanh(w (n - 1))`` with
      ``w = C(0.99) / T`` and ``c_w = 1 / 0.99``; ``C = arctanh`` gives lam = 1 at
      n = alpha N (the property the seed states); ``C = arctan`` is the symbol as
      printed. Clipped to 1 beyond.
    * ``linear``: ``lam0 + (1 - lam0) min(1, (n - 1) / T)``.
    * ``exp``: ``1 - (1 - lam0) exp(-k (n - 1))`` with ``k = ln(100) / T``, so the gap
      1 - lam shrinks to 1% of its start at n = alpha N.

    ``T <= 0`` (``alpha N <= 1``, e.g. the seed's alpha = 1e-5) is the limit of an
    infinitely fast schedule: lam0 at n = 1, then 1.
    """
    if n < 1:
        raise ValueError(f"n: must be >= 1, got {n}")
    if kind == "constant" or lam0 == 1.0:
        return float(lam0)
    steps = n - 1
    t_end = alpha * num_iters - 1.0
    if t_end <= 0:
        return float(lam0) if steps == 0 else 1.0
    if kind == "tanh":
        c = math.atanh(0.99) if tanh_constant == "arctanh" else math.atan(0.99)
        frac = math.tanh(c / t_end * steps) / 0.99
    elif kind == "linear":
        frac = steps / t_end
    elif kind == "exp":
        frac = 1.0 - math.exp(-math.log(100.0) / t_end * steps)
    else:
        raise ValueError(f"hurl.schedule: unknown schedule {kind!r}")
    return float(min(1.0, lam0 + (1.0 - lam0) * frac))


def lam_at_frames(cfg: HuRLConfig, phase_frames: int) -> float:
    """lam after ``phase_frames`` inner frames of the current phase (1 when disabled)."""
    if not cfg.enabled:
        return 1.0
    n = 1 + phase_frames // cfg.iter_frames
    return lam_schedule(
        n,
        kind=cfg.schedule,
        lam0=cfg.lam0,
        alpha=cfg.alpha,
        num_iters=cfg.num_iters,
        tanh_constant=cfg.tanh_constant,
    )


# ----------------------------------------------------------------- heuristics


def zero_heuristic(obs: Tensor) -> Tensor:
    """h = 0: HuRL-zero, a pure discount reduction."""
    return obs.new_zeros(obs.shape[:-1])


def reacher_distance(obs: Tensor) -> Tensor:
    """Fingertip-to-target distance from a Reacher-v5 observation.

    Reacher-v5 observations end with ``fingertip - target`` (x, y) at indices 8:10.
    """
    return obs[..., 8:10].norm(dim=-1)


def make_distance_heuristic(success_radius: float = 0.01, scale: float = 100.0) -> Heuristic:
    """The seed's sparse-Reacher heuristic ``h(s) = r(s) - scale * ||e(s) - g(s)||``.

    The sparse reward is 0 within ``success_radius`` of the target and -1
    elsewhere, so ``h(s) = -1[d > radius] - scale * d``.
    """
    # Same formula as bilevel_torchrl.envs.sparse_reacher_heuristic (a test checks it),
    # without its per-call validation, since it runs on every sampled batch.
    def h(obs: Tensor) -> Tensor:
        d = reacher_distance(obs)
        return -(d > success_radius).to(obs.dtype) - scale * d

    return h


class MCHeuristic(nn.Module):
    """Monte-Carlo regression heuristic: an MLP fitted to discounted returns.

    ``fit`` regresses the empirical discounted return-to-go of offline
    trajectories (``scripts/collect_offline.py``) with least squares, as in the
    seed (Adam 1e-3, minibatch 128, 30 epochs, (256, 256) hidden).
    """

    def __init__(self, obs_dim: int, hidden=(256, 256), activation: type[nn.Module] = nn.ReLU):
        super().__init__()
        layers: list[nn.Module] = []
        d = obs_dim
        for w in hidden:
            layers += [nn.Linear(d, w), activation()]
            d = w
        layers.append(nn.Linear(d, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: Tensor) -> Tensor:
        """h(obs) of shape ``obs.shape[:-1]``."""
        return self.net(obs).squeeze(-1)

    def fit(
        self,
        obs: Tensor,
        returns: Tensor,
        *,
        epochs: int = 30,
        lr: float = 1e-3,
        batch_size: int = 128,
        generator: torch.Generator | None = None,
    ) -> list[float]:
        """Least-squares fit; returns the mean loss of each epoch."""
        if obs.shape[0] != returns.shape[0] or obs.shape[0] == 0:
            raise ValueError(
                f"obs/returns: need equal, non-zero lengths, got {obs.shape[0]} and "
                f"{returns.shape[0]}"
            )
        opt = torch.optim.Adam(self.parameters(), lr=lr)
        dev = next(self.parameters()).device
        obs, returns = obs.to(dev), returns.to(dev).reshape(-1)
        losses = []
        for _ in range(epochs):
            perm = torch.randperm(obs.shape[0], generator=generator).to(dev)
            total, count = 0.0, 0
            for i in range(0, obs.shape[0], batch_size):
                idx = perm[i : i + batch_size]
                loss = (self(obs[idx]) - returns[idx]).pow(2).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * idx.numel()
                count += idx.numel()
            losses.append(total / count)
        return losses


def discounted_returns(reward: Tensor, done: Tensor, gamma: float) -> Tensor:
    """Return-to-go ``G_t = r_t + gamma G_{t+1} (1 - done_t)`` along the last dim of ``[..., T]``.

    ``done`` marks the last step of each trajectory (terminated or truncated);
    a trajectory cut by the end of the data is treated as ending there.
    """
    g = torch.zeros_like(reward[..., -1])
    out = torch.empty_like(reward)
    notdone = (~done.bool()).to(reward.dtype)
    for t in range(reward.shape[-1] - 1, -1, -1):
        g = reward[..., t] + gamma * g * notdone[..., t]
        out[..., t] = g
    return out


def load_offline(path: str) -> dict[str, Tensor]:
    """Load a file written by ``scripts/collect_offline.py``.

    Keys: ``observation [M, o]``, ``action [M, a]``, ``reward [M]``, ``done [M]``,
    ``mc_return [M]`` (discounted with the stored ``gamma``), ``gamma``.
    """
    data = load_data(path)  # weights-only: tensors and plain data, nothing else
    if not isinstance(data, dict):
        raise ValueError(f"mc_path: {path!r} holds a {type(data).__name__}, not a dict of tensors")
    for k in ("observation", "action", "mc_return"):
        if k not in data:
            raise ValueError(f"mc_path: {path!r} lacks the key {k!r}")
    return data


def check_offline_gamma(data: dict, gamma: float, path: str) -> float:
    """The discount of the file's ``mc_return``; ValueError naming both unless it is ``gamma``.

    The heuristic regresses these returns, so it estimates values of the file's discount:
    with another ``sac.gamma`` its scale (about r / (1 - gamma)) would be wrong. The file
    stores gamma in float32, hence the tolerance.
    """
    if "gamma" not in data:
        raise ValueError(f"hurl.mc_path: {path!r} does not record the gamma its mc_return was "
                         f"discounted with (re-collect it with scripts/collect_offline.py)")
    g_file = float(torch.as_tensor(data["gamma"]).reshape(-1)[0])
    if not math.isclose(g_file, float(gamma), rel_tol=1e-6, abs_tol=1e-7):
        raise ValueError(
            f"hurl.mc_path: {path!r} holds returns discounted with gamma={g_file:.6g}, but "
            f"sac.gamma={float(gamma):.6g}: re-collect with scripts/collect_offline.py "
            f"--gamma {float(gamma):.6g}, or set sac.gamma={g_file:.6g}")
    return g_file


def fit_mc_heuristic(cfg: HuRLConfig, obs_dim: int, device, seed: int = 0, *,
                     gamma: float) -> MCHeuristic:
    """Fit the ``mc`` heuristic from ``cfg.mc_path``, whose returns must be discounted with
    ``gamma`` (the learner's ``sac.gamma``; checked before any fitting)."""
    data = load_offline(cfg.mc_path)
    check_offline_gamma(data, gamma, cfg.mc_path)
    act = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}[cfg.mc_activation]
    h = MCHeuristic(obs_dim, cfg.mc_hidden, activation=act).to(device)
    gen = torch.Generator().manual_seed(seed)
    h.fit(
        data["observation"].float(),
        data["mc_return"].float(),
        epochs=cfg.mc_epochs,
        lr=cfg.mc_lr,
        batch_size=cfg.mc_batch_size,
        generator=gen,
    )
    h.requires_grad_(False)
    return h


class PrevCriticHeuristic:
    """h(s) = V_prev(s) = min_i Q_prev_i(s, mu_prev(s)) of a frozen snapshot.

    ``mu_prev`` is the previous configuration's deterministic (mean) action:
    it gives a lower-variance heuristic than a sampled soft value. Before the
    first snapshot the heuristic is zero.

    A heuristic without HuRL's improvability guarantee. Seed 001's Prop. 4.5 makes
    h = Q(s, pi') improvable (so that Prop. 4.4's V~* >= h holds) only when
    Q(s, a) <= (B h)(s, a) everywhere in the MDP being solved. Here Q_prev is a learned
    soft critic of the previous configuration's MDP (another target, another reward),
    read in the current one: nothing makes it satisfy that condition, so h need not
    be improvable, and it can overestimate (e.g. when the new target is harder to
    reach than the old one, Q_prev still predicts the old, higher return).
    """

    def __init__(self) -> None:
        self._fn: Heuristic | None = None

    def snapshot(self, value_fn: Heuristic) -> None:
        """Freeze ``value_fn`` (deep-copied by the caller's ``make_value_fn``)."""
        self._fn = value_fn

    @property
    def ready(self) -> bool:
        """Whether a snapshot has been taken."""
        return self._fn is not None

    def __call__(self, obs: Tensor) -> Tensor:
        if self._fn is None:
            return zero_heuristic(obs)
        with torch.no_grad():
            return self._fn(obs)


def frozen_copy(module: nn.Module) -> nn.Module:
    """A deep copy with gradients off (for heuristic snapshots)."""
    m = copy.deepcopy(module)
    m.requires_grad_(False)
    return m


def make_heuristic(cfg, success_radius: float, obs_dim: int, device, prev_critic) -> Heuristic:
    """The heuristic ``cfg.hurl.heuristic`` names for a ``SACConfig`` ``cfg``: zero, the
    sparse-Reacher distance, a Monte-Carlo fit of ``hurl.mc_path`` (zero while HuRL is off:
    nothing to fit), or ``prev_critic`` (the :class:`PrevCriticHeuristic` given)."""
    h = cfg.hurl
    if h.heuristic == "zero":
        return zero_heuristic
    if h.heuristic == "distance":
        return make_distance_heuristic(success_radius, h.distance_scale)
    if h.heuristic == "mc":
        if not h.mc_path or not h.enabled:
            return zero_heuristic
        return fit_mc_heuristic(h, obs_dim, device, cfg.seed, gamma=cfg.gamma)
    return prev_critic


def frozen_policy_value(actor_net, backend, action_spec, device) -> Heuristic:
    """V(s) = min_i Q_i(s, mu(s)) of frozen copies of the actor and the critics (the
    ``prev_critic`` snapshot taken at a configuration change); ``mu`` is the mean action."""
    actor_net = frozen_copy(actor_net)
    act_dim = action_spec.shape[-1]
    low = action_spec.space.low.reshape(-1, act_dim)[0].to(device)
    high = action_spec.space.high.reshape(-1, act_dim)[0].to(device)
    q = backend.frozen_q()

    def v(obs: Tensor) -> Tensor:
        shape = obs.shape[:-1]
        o = obs.reshape(-1, obs.shape[-1])
        loc, _ = actor_net(o)
        a = (high + low) / 2 + (high - low) / 2 * torch.tanh(loc)
        return q(o, a).min(0)[0].reshape(shape)

    return v
