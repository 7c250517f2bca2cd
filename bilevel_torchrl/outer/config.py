"""Typed config of the PPO configurator (the upper-level learner).

Time units: an *outer step* k is one configuration change followed by an inner
phase; an *outer episode* is K outer steps; an *outer iteration* is one PPO
update over a batch of lanes x K outer steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import _validate as v


@dataclass
class PPOConfig:
    """PPO over target shifts (dx, dy); one update per outer iteration."""

    hidden: tuple[int, ...] = (64, 64)
    """Widths of the hidden layers of the policy and of the value net (tanh)."""

    lr: float = 3e-4
    """Adam step size of policy and value net."""

    gae_lambda: float = 0.95
    """GAE's bias-variance parameter (not the seed's lambda, which is
    ``upper.upper_discount`` and GAE's gamma)."""

    clip_epsilon: float = 0.2
    """PPO's ratio clip."""

    epochs: int = 10
    """Passes over the batch per outer iteration."""

    minibatch_size: int = 32
    """Outer transitions per gradient step (the batch is lanes x K)."""

    entropy_coeff: float = 1e-3
    """Weight of the entropy bonus."""

    critic_coeff: float = 0.5
    """Weight of the value loss."""

    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""

    normalize_advantage: bool = True
    """Standardise advantages within each minibatch."""

    init_log_std: float = -0.5
    """Initial log std of the pre-tanh Gaussian (state-independent, learned)."""

    def __post_init__(self):
        o = "PPOConfig"
        self.hidden = v.layers(f"{o}.hidden", self.hidden)
        self.lr = v.real(f"{o}.lr", self.lr, low=0.0, low_open=True)
        self.gae_lambda = v.real(f"{o}.gae_lambda", self.gae_lambda, low=0.0, high=1.0)
        self.clip_epsilon = v.real(f"{o}.clip_epsilon", self.clip_epsilon, low=0.0, low_open=True)
        self.epochs = v.integer(f"{o}.epochs", self.epochs, 1)
        self.minibatch_size = v.integer(f"{o}.minibatch_size", self.minibatch_size, 1)
        self.entropy_coeff = v.real(f"{o}.entropy_coeff", self.entropy_coeff, low=0.0)
        self.critic_coeff = v.real(f"{o}.critic_coeff", self.critic_coeff, low=0.0)
        self.max_grad_norm = v.real(f"{o}.max_grad_norm", self.max_grad_norm, low=0.0,
                                    low_open=True)
        self.normalize_advantage = v.boolean(f"{o}.normalize_advantage", self.normalize_advantage)
        self.init_log_std = v.real(f"{o}.init_log_std", self.init_log_std, low=-10.0, high=2.0)
