"""ConfiguratorEnv: seed 000's upper-level MDP M_U over a configuration box, as a TorchRL env.

It drives both levels (the upper MDP over a lane group of its one lane), so it lives beside
the nested trainer.

A TorchRL face of ``bilevel_torchrl.upper.UpperMDP``, the one definition of M_U that
the nested trainer rolls out too: one lane (batch size ``[]``) over one lane's lower level.
State: the realized target (x, y) in [-bounds, bounds]^2 (plus optional features), or any
d-dimensional configuration of a ``box.ConfigBox``. Action b = (dx, dy) (d entries), each
component in [-max_shift, max_shift]. One outer step:
requested target = clip(realized + b), the lane configures it (returning the
realized target), trains for N = ``phase_frames`` inner frames and evaluates J; the
reward is

    R = J(new target) - lambda_cost * ||b||_2      ("cooperative")
    R = -J(new target) - lambda_cost * ||b||_2     ("adversarial")

An outer episode has K = ``horizon`` outer steps (``terminated`` at the end: the
K steps are the whole upper MDP M_U, whose optimum is K sweeps of upper VI),
from a fixed start or a uniform draw over the box.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..envs import SingleLane
from ..lower import LaneGroup, PerLane, SerialExecutor
from ..objective import configurator_reward
from ..upper import UpperConfig, UpperMDP

__all__ = ["ConfiguratorEnv"]


class ConfiguratorEnv(EnvBase):
    """The upper-level MDP over one pluggable lane (batch size ``[]``).

    Args:
        cfg: the configurator config.
        lane: a :class:`~bilevel_torchrl.envs.SingleLane` (configure / train / evaluate).
        seed: seeds the uniform reset draws; ``set_seed`` re-seeds them.
        box: the configuration space (``box.ConfigBox``); None: the one of ``cfg``
            (``upper.default_box``: Reacher's target box unless ``cfg.low``/``cfg.high``).

    Keys (d = 2 on Reacher): ``observation`` ``[d + len(cfg.features)]`` (``upper.UpperMDP``'s: the realized
    target / bounds, then "time" = k / K and/or "return" = J of the current target),
    ``target`` ``[d]`` (realized), ``inner_return`` ``[1]`` (J after the step; J of the
    start at a reset when the "return" feature is on, else 0), ``cost`` ``[1]``,
    ``action`` ``[d]``, ``reward`` ``[1]``, ``done`` / ``terminated`` / ``truncated``. All
    float32. The last ``lane.train`` output is in ``last_train_info``. Run several lanes
    with ``SerialEnv``/``ParallelEnv``, one lane object per env.

    Actions outside the bounds are clipped to them, and the cost is that of
    the clipped (applied) shift; a NaN or inf action raises ValueError.
    """

    def __init__(self, cfg: UpperConfig, lane: SingleLane, seed: int | None = None,
                 box=None):
        if not isinstance(cfg, UpperConfig):
            raise ValueError(f"cfg: must be a UpperConfig, got {type(cfg).__name__}")
        missing = [m for m in ("configure", "train", "evaluate")
                   if not callable(getattr(lane, m, None))]
        if missing:
            raise ValueError(f"lane: must implement configure/train/evaluate, "
                             f"{type(lane).__name__} lacks {missing}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: must be an int or None, got {seed!r}")
        super().__init__(batch_size=torch.Size([]))
        self.cfg = cfg
        self.lane = lane
        # Unseeded: drawn from torch's global generator, so torch.manual_seed
        # still makes runs repeat.
        self._gen = torch.Generator()
        self._gen.manual_seed(seed if seed is not None else int(torch.randint(2**62, ())))
        # The lane's calls share this process's random streams (rng=None is a snapshot
        # that the group then keeps as its own).
        self.mdp = UpperMDP(cfg, SerialExecutor([LaneGroup(PerLane([lane]),
                                                           inner_reset=cfg.inner_reset)]),
                            generator=self._gen, box=box)
        d = self.dim = self.mdp.dim
        self._frames = 0  # inner frames the lane has trained on (the "frames_trained" feature)
        self._state = None
        self.last_train_info: dict = {}
        obs_dim = self.mdp.obs_dim
        f32 = torch.float32
        self.observation_spec = Composite(
            observation=Unbounded((obs_dim,), dtype=f32),
            target=Unbounded((d,), dtype=f32),
            inner_return=Unbounded((1,), dtype=f32),
            cost=Unbounded((1,), dtype=f32),
        )
        s = self.mdp.box.max_shift_vec.float()
        self.action_spec = Bounded(-s, s, (d,), dtype=f32)
        self.reward_spec = Unbounded((1,), dtype=f32)
        self.done_spec = Composite(
            done=Categorical(2, (1,), dtype=torch.bool),
            terminated=Categorical(2, (1,), dtype=torch.bool),
            truncated=Categorical(2, (1,), dtype=torch.bool),
        )

    def _obs(self, cost: float) -> dict:
        st = self._state
        return {
            "observation": self.mdp.observation(st)[0],
            "target": st.targets[0].clone(),
            "inner_return": st.J.reshape(1).clone(),
            "cost": torch.tensor([cost], dtype=torch.float32),
        }

    def upper_reward(self, J: float, shift: torch.Tensor) -> float:
        """R for return J after applying ``shift``: (+/-)J - lambda_cost * ||w * shift||_2."""
        cost = self.mdp.box.cost(shift.to(torch.float64), self.cfg.lambda_cost)
        return float(configurator_reward(torch.tensor(J, dtype=torch.float64), cost,
                                         self.cfg.objective))

    # -------------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._state = self.mdp.reset(self._frames)
        false = torch.zeros(1, dtype=torch.bool)
        out = self._obs(0.0)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().to(torch.float32).reshape(-1)
        if action.shape != (self.dim,) or not bool(torch.isfinite(action).all()):
            raise ValueError(f"action: must be a finite shift of {self.dim} entries "
                             f"{list(self.mdp.box.names)}, got {action.tolist()}")
        step, res, _ = self.mdp.step(self._state, action.reshape(1, self.dim))
        self._frames += int(res.frames)
        self.last_train_info = dict(res.metrics)
        self._state = step.state
        end = torch.tensor([step.done])
        out = self._obs(float(step.cost[0]))
        out.update(reward=step.reward.reshape(1).float(), done=end.clone(),
                   terminated=end, truncated=torch.zeros(1, dtype=torch.bool))
        return TensorDict(out, batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._gen.manual_seed(int(seed))
