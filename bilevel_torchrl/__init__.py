"""bilevel_torchrl: deep RL for bi-level configurable MDPs.

An upper-level *configurator* changes the environment, a lower-level *agent*
learns in each configured environment, and the agent's return minus the cost
of the change is the configurator's reward.

Subpackages:
    tabular  exact finite-MDP math of both seeds (bi-level value iteration,
             error bounds, HuRL reshaping), batched in torch.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``bilevel_torchrl.train``: :func:`bilevel_torchrl.api.train`, imported on first use (the
    package itself stays light to import)."""
    if name == "train":
        from .api import train

        return train
    raise AttributeError(f"module 'bilevel_torchrl' has no attribute {name!r}")
