"""A configurator of one's own, as a plugin: a direction search over the configuration box.

Every lane moves along one direction ``u`` in [-1, 1]^d (the shift ``u * max_shift`` at each
outer step); while training, each lane tries ``u`` plus Gaussian noise, and each update moves
``u`` toward the tries whose outer episodes returned most (a (mu, lambda) evolution strategy
with mu = 1). It is small on purpose: what it shows is the protocol (docs/extending.md).

Loaded by ``plugins: [examples.pendulum.direction_search]``, which registers it as
``trainer.configurator: direction_search``; ``"examples.pendulum.direction_search:
DirectionSearch"`` names the class itself.
"""

from __future__ import annotations

import torch

from bilevel_torchrl.plugins import register_configurator


class DirectionSearch:
    """The configurator protocol: ``act``, ``update``, ``state_dict``, ``load_state_dict``,
    ``learns`` (and ``log_prefix`` for its TensorBoard tags)."""

    learns = True                 # update() changes the policy (and its stats are logged)
    log_prefix = "direction"      # its update's statistics: outer/direction/<name>

    def __init__(self, box, lanes, seed, obs_dim, upper, device, sigma=0.5, step=0.5):
        if not (float(sigma) > 0 and 0 < float(step) <= 1):
            raise ValueError(f"trainer.configurator_args: sigma > 0 and step in (0, 1], got "
                             f"sigma={sigma!r}, step={step!r}")
        self.max_shift = box.max_shift_vec.float()       # [d]
        self.lanes, self.sigma, self.step = int(lanes), float(sigma), float(step)
        self.u = torch.zeros(box.dim)                    # the direction, in units of max_shift
        self.gen = torch.Generator().manual_seed(int(seed))
        self.tries = torch.zeros(self.lanes, box.dim)    # each lane's direction this episode

    def act(self, td, deterministic=False):
        """Write each lane's shift ``[L, d]`` into ``td["action"]``; at an episode's first
        outer step (``td["step"] == 0``) draw the lanes' tries."""
        if not deterministic and bool((td["step"] == 0).all()):
            noise = torch.randn(self.lanes, self.u.numel(), generator=self.gen)
            self.tries = (self.u + self.sigma * noise).clamp(-1, 1)
        u = self.u.expand(self.lanes, -1) if deterministic else self.tries
        td.set("action", u * self.max_shift)
        return td

    def update(self, batch):
        """Learn from one outer episode per lane (``batch`` ``[L, K]``: ``action``,
        ``("next", "raw_reward")``, ...); returns the statistics to log."""
        returns = batch["next", "raw_reward"].sum(dim=(1, 2))           # [L]
        best = int(returns.argmax())
        self.u = (1 - self.step) * self.u + self.step * self.tries[best]
        return {"best_return": float(returns[best]), "mean_return": float(returns.mean()),
                "direction_norm": float(self.u.norm())}

    def state_dict(self):
        return {"u": self.u.clone(), "tries": self.tries.clone(), "gen": self.gen.get_state()}

    def load_state_dict(self, state):
        self.u, self.tries = state["u"].clone(), state["tries"].clone()
        self.gen.set_state(state["gen"])


register_configurator("direction_search", DirectionSearch)
