"""Networks of the inner SAC learner.

* ``make_actor``: a TorchRL ``ProbabilisticActor`` with a ``TanhNormal`` head
  (an MLP giving loc and a softplus scale, squashed into the action bounds).
* ``make_qvalue``: one TorchRL Q network ``Q(observation, action)``;
  ``SACLoss`` stacks two copies of its parameters (the reference path).
* ``BatchedQ``: both critics in one set of batched weights ``[E, out, in]``,
  run with ``baddbmm`` (the fused path). ``BatchedQ.from_params`` copies the
  stacked parameters of the reference path, so both paths can be compared on
  one set of weights.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import Tensor, nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

_ACT = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


def activation_class(name: str) -> type[nn.Module]:
    """The torch module class of an activation name (relu, tanh, elu)."""
    return _ACT[name]


def make_actor_net(obs_dim: int, act_dim: int, hidden, activation: str, device) -> nn.Sequential:
    """MLP -> (loc, scale): the plain module shared by both update paths."""
    mlp = MLP(
        in_features=obs_dim,
        out_features=2 * act_dim,
        num_cells=list(hidden),
        activation_class=_ACT[activation],
        device=device,
    )
    return nn.Sequential(mlp, NormalParamExtractor())


def make_actor(actor_net: nn.Module, action_spec, obs_key="observation") -> ProbabilisticActor:
    """Wrap ``actor_net`` as a TanhNormal ``ProbabilisticActor`` within the spec's bounds."""
    module = TensorDictModule(actor_net, in_keys=[obs_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )


def make_qvalue(obs_dim: int, act_dim: int, hidden, activation: str, device) -> ValueOperator:
    """One Q network reading ``observation`` and ``action``."""
    mlp = MLP(
        in_features=obs_dim + act_dim,
        out_features=1,
        num_cells=list(hidden),
        activation_class=_ACT[activation],
        device=device,
    )
    return ValueOperator(mlp, in_keys=["observation", "action"])


class BatchedQ(nn.Module):
    """An ensemble of ``E`` MLP critics in batched weights.

    Layer ``l`` holds ``weight_l`` of shape ``[E, out, in]`` and ``bias_l`` of
    shape ``[E, 1, out]``; one ``baddbmm`` runs the layer of every critic (one
    kernel instead of E).
    """

    def __init__(self, in_dim: int, hidden, activation: str, num_nets: int = 2, device=None):
        super().__init__()
        sizes = [in_dim, *hidden, 1]
        self.num_nets = num_nets
        self.act = _ACT[activation]()
        self._relu = activation == "relu"
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.empty(num_nets, fan_out, fan_in, device=device)
            b = torch.empty(num_nets, 1, fan_out, device=device)
            bound = 1.0 / math.sqrt(fan_in)
            # Same init as nn.Linear (kaiming-uniform weights, uniform bias).
            for e in range(num_nets):
                nn.init.kaiming_uniform_(w[e], a=math.sqrt(5))
            nn.init.uniform_(b, -bound, bound)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, obs: Tensor, action: Tensor, params: list[Tensor] | None = None) -> Tensor:
        """Q values ``[E, B]`` of a batch ``obs [B, o]``, ``action [B, a]``.

        ``params`` (weights then biases, as ``flat_params``) replaces the module's
        own tensors, e.g. detached ones for the actor loss.
        """
        if params is None:
            ws, bs = list(self.weights), list(self.biases)
        else:
            n = len(self.weights)
            ws, bs = params[:n], params[n:]
        x = torch.cat([obs, action], dim=-1)
        # Every critic reads the same input: an expanded (stride-0) view, no copy.
        y = x.unsqueeze(0).expand(ws[0].shape[0], -1, -1)
        last = len(ws) - 1
        for i in range(len(ws)):
            y = torch.baddbmm(bs[i], y, ws[i].transpose(1, 2))
            if i < last:
                # In place: baddbmm's backward does not need its output (~5% faster).
                y = y.relu_() if self._relu else self.act(y)
        return y.squeeze(-1)

    def flat_params(self) -> list[Tensor]:
        """Weights then biases, in layer order."""
        return [*self.weights, *self.biases]

    @torch.no_grad()
    def load_from_stacked(self, stacked) -> None:
        """Copy weights from the stacked TorchRL critic params (``SACLoss.qvalue_network_params``).

        ``stacked`` is a TensorDict with leading dim ``E`` whose leaves are the
        ``nn.Linear`` weights ``[E, out, in]`` and biases ``[E, out]`` in layer order.
        """
        leaves = [v for _, v in sorted(_linear_leaves(stacked))]
        ws = [v for k, v in leaves if k == "weight"]
        bs = [v for k, v in leaves if k == "bias"]
        if len(ws) != len(self.weights):
            raise ValueError(f"stacked: expected {len(self.weights)} layers, got {len(ws)}")
        for dst, src in zip(self.weights, ws, strict=True):
            dst.copy_(src)
        for dst, src in zip(self.biases, bs, strict=True):
            dst.copy_(src.unsqueeze(1))


def _linear_leaves(td):
    """(layer index, (kind, tensor)) pairs of a stacked MLP param TensorDict."""
    out = []
    for key, val in td.items(include_nested=True, leaves_only=True):
        key = key if isinstance(key, tuple) else (key,)
        kind = key[-1]
        idx = int(key[-2]) if key[-2].isdigit() else 0
        out.append((idx * 2 + (0 if kind == "weight" else 1), (kind, val)))
    return out


def sample_tanh_normal(
    loc: Tensor, scale: Tensor, low: Tensor, high: Tensor, noise: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Reparameterised TanhNormal sample in ``[low, high]`` and its log-probability.

    The same computation as ``TanhNormal.rsample_and_log_prob`` (the score of the
    exact pre-tanh value), written out so the fused path avoids the
    distribution objects. Draws ``noise`` with ``normal_`` when not given, the
    way ``torch.distributions.Normal.rsample`` does, so both paths consume the
    random stream alike.
    """
    if noise is None:
        noise = torch.empty_like(loc).normal_()
    u = loc + scale * noise
    half = (high - low) / 2
    mid = (high + low) / 2
    t = torch.tanh(u)
    a = mid + half * t
    # log N(u; loc, scale) = -noise^2/2 - log(scale) - log(2 pi)/2
    log_n = -0.5 * noise.pow(2) - scale.log() - 0.5 * math.log(2 * math.pi)
    log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u)) + half.log()
    return a, (log_n - log_det).sum(-1)
