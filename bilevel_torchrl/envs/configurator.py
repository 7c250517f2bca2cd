"""ConfiguratorEnv: seed 000's upper-level MDP M_U over Reacher targets, as a TorchRL env.

State: the realized target (x, y) in [-bounds, bounds]^2 (plus optional
features). Action b = (dx, dy), each component in [-max_shift, max_shift].
One outer step: requested target = clip(realized + b), the oracle configures
it (returning the realized target), trains for ``inner_frames`` inner frames
and evaluates J; the reward is

    R = J(new target) - lambda_cost * ||b||_2      ("cooperative")
    R = -J(new target) - lambda_cost * ||b||_2     ("adversarial")

An outer episode has K = ``horizon`` outer steps (``terminated`` at the end: the
K steps are the whole upper MDP M_U, whose optimum is K sweeps of upper VI),
from a fixed start or a uniform draw over the box. The reward and the
configuration step are ``bilevel_torchrl.objective``'s, shared with the
nested trainer.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..objective import change_cost, configurator_reward, next_target
from .config import ConfiguratorConfig
from .oracles import AnalyticOracle, InnerOracle, TabularOracle

__all__ = ["AnalyticOracle", "ConfiguratorEnv", "InnerOracle", "TabularOracle"]


class ConfiguratorEnv(EnvBase):
    """The upper-level MDP with a pluggable inner oracle (batch size ``[]``: one lane).

    Args:
        cfg: the configurator config.
        oracle: an :class:`InnerOracle` (configure / train / evaluate).
        seed: seeds the uniform reset draws; ``set_seed`` re-seeds them.

    Keys: ``observation`` ``[2 + len(cfg.features)]`` (the realized target,
    then "time" = k / K and/or "return" = J of the current target), ``target``
    ``[2]`` (realized), ``inner_return`` ``[1]`` (J after the step; J of the
    start at a reset when the "return" feature is on, else 0), ``cost``
    ``[1]``, ``action`` ``[2]``, ``reward`` ``[1]``, ``done`` / ``terminated`` /
    ``truncated``. All float32. The last ``oracle.train`` output is in
    ``last_train_info``. Run several lanes with ``SerialEnv``/``ParallelEnv``,
    one oracle per lane.

    Actions outside the bounds are clipped to them, and the cost is that of
    the clipped (applied) shift; a NaN or inf action raises ValueError.
    """

    def __init__(self, cfg: ConfiguratorConfig, oracle: InnerOracle, seed: int | None = None):
        if not isinstance(cfg, ConfiguratorConfig):
            raise ValueError(f"cfg: must be a ConfiguratorConfig, got {type(cfg).__name__}")
        missing = [m for m in ("configure", "train", "evaluate")
                   if not callable(getattr(oracle, m, None))]
        if missing:
            raise ValueError(f"oracle: must implement configure/train/evaluate, "
                             f"{type(oracle).__name__} lacks {missing}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: must be an int or None, got {seed!r}")
        super().__init__(batch_size=torch.Size([]))
        self.cfg = cfg
        self.oracle = oracle
        # Unseeded: drawn from torch's global generator, so torch.manual_seed
        # still makes runs repeat.
        self._gen = torch.Generator()
        self._gen.manual_seed(seed if seed is not None else int(torch.randint(2**62, ())))
        self._k = 0
        self._target = torch.tensor(cfg.start_target, dtype=torch.float32)
        self._J = 0.0
        self.last_train_info: dict = {}
        obs_dim = 2 + len(cfg.features)
        f32 = torch.float32
        self.observation_spec = Composite(
            observation=Unbounded((obs_dim,), dtype=f32),
            target=Unbounded((2,), dtype=f32),
            inner_return=Unbounded((1,), dtype=f32),
            cost=Unbounded((1,), dtype=f32),
        )
        s = cfg.max_shift
        self.action_spec = Bounded(-s, s, (2,), dtype=f32)
        self.reward_spec = Unbounded((1,), dtype=f32)
        self.done_spec = Composite(
            done=Categorical(2, (1,), dtype=torch.bool),
            terminated=Categorical(2, (1,), dtype=torch.bool),
            truncated=Categorical(2, (1,), dtype=torch.bool),
        )

    # -------------------------------------------------------------------- helpers
    def _configure(self, target: torch.Tensor) -> torch.Tensor:
        real = self.oracle.configure(target)
        real = torch.as_tensor(real, dtype=torch.float32).reshape(-1)
        if real.shape != (2,) or not bool(torch.isfinite(real).all()):
            raise ValueError(f"oracle.configure: must return a finite target [2], got {real}")
        return real

    def _obs(self, cost: float) -> dict:
        feats = [self._target]
        for f in self.cfg.features:
            if f == "time":
                feats.append(torch.tensor([self._k / self.cfg.horizon], dtype=torch.float32))
            else:
                feats.append(torch.tensor([self._J], dtype=torch.float32))
        return {
            "observation": torch.cat(feats),
            "target": self._target.clone(),
            "inner_return": torch.tensor([self._J], dtype=torch.float32),
            "cost": torch.tensor([cost], dtype=torch.float32),
        }

    def upper_reward(self, J: float, shift: torch.Tensor) -> float:
        """R for return J after applying ``shift``: (+/-)J - lambda_cost * ||shift||_2."""
        return float(configurator_reward(torch.tensor(J, dtype=torch.float64),
                                         shift.to(torch.float64), self.cfg.lambda_cost,
                                         self.cfg.objective))

    # -------------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.cfg.bounds
        if self.cfg.reset_mode == "fixed":
            start = torch.tensor(self.cfg.start_target, dtype=torch.float32)
        else:
            start = (torch.rand(2, generator=self._gen) * 2 - 1) * b
        self._target = self._configure(start)
        self._k = 0
        self._J = float(self.oracle.evaluate()) if "return" in self.cfg.features else 0.0
        false = torch.zeros(1, dtype=torch.bool)
        out = self._obs(0.0)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().to(torch.float32).reshape(-1)
        if action.shape != (2,) or not bool(torch.isfinite(action).all()):
            raise ValueError(f"action: must be a finite (dx, dy), got {action.tolist()}")
        requested, shift = next_target(self._target, action, self.cfg.max_shift, self.cfg.bounds)
        self._target = self._configure(requested)
        self.last_train_info = dict(self.oracle.train(self.cfg.inner_frames) or {})
        J = float(self.oracle.evaluate())
        if not math.isfinite(J):
            raise ValueError(f"oracle.evaluate: must return a finite J, got {J}")
        self._J = J
        self._k += 1
        reward = self.upper_reward(J, shift)
        cost = float(change_cost(shift.to(torch.float64), self.cfg.lambda_cost))
        end = torch.tensor([self._k >= self.cfg.horizon])
        out = self._obs(cost)
        out.update(reward=torch.tensor([reward], dtype=torch.float32), done=end.clone(),
                   terminated=end, truncated=torch.zeros(1, dtype=torch.bool))
        return TensorDict(out, batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._gen.manual_seed(int(seed))
