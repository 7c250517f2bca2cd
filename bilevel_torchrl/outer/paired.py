"""PAIRED (Dennis et al., "Emergent Complexity and Zero-shot Transfer via Unsupervised
Environment Design", NeurIPS 2020): an adversary rewarded by the regret of a protagonist
learner against an antagonist.

The run's ``trainer.lanes`` come in two halves, one lane group each (``inner.lane_groups=2``):
lanes ``[0, n)`` train the protagonist (group 0, the student PAIRED produces), lanes
``[n, 2n)`` the antagonist (group 1). The adversary is the main job's PPO configurator over
shifts (:class:`.ppo.PPOConfigurator`): it acts on the protagonist's half, and its shifts are
applied to both halves, so that lane i and lane n + i stay on one configuration (both halves
start at ``upper.start_config``). Its reward at outer step k is dcd's regret estimate on that
configuration, the antagonist's best evaluation episode against the protagonist's mean,
minus the change cost:

    R_k = max_e J_ant,e - mean_e J_pro,e - lambda_cost ||w * b_k||

(``J_max`` and ``J`` of the two lanes). The papers' adversary builds a level from scratch
each episode; here it moves the configuration through the upper MDP, as the adversarial
PPO does with -J, so that the comparison of the two differs by the objective alone.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .ppo import PPOConfigurator

#: The lane group of each learner.
ROLES = {"protagonist": 0, "antagonist": 1}


def regret(J_pro: torch.Tensor, J_ant_max: torch.Tensor) -> torch.Tensor:
    """dcd's regret estimate: the antagonist's highest episode return minus the
    protagonist's mean one (``J`` is that mean, ``J_max`` the highest)."""
    return J_ant_max - J_pro


class PAIRED:
    """The PAIRED configurator: ``adversary`` (a PPO configurator) over ``lanes`` / 2 lane
    pairs; ``reward_scale`` multiplies the adversary's reward, as ``trainer.reward_scale``
    does the other configurators'."""

    log_prefix = "paired"
    learns = True
    roles = ROLES

    def __init__(self, adversary: PPOConfigurator, lanes: int, reward_scale: float = 1.0):
        if lanes < 2 or lanes % 2:
            raise ValueError(f"trainer.lanes: PAIRED pairs a protagonist's lane with an "
                             f"antagonist's, so it must be even, got {lanes}")
        self.adversary, self.n, self.reward_scale = adversary, lanes // 2, float(reward_scale)

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        """The adversary's shifts for the protagonist's lanes, the same for the antagonist's."""
        n = self.n
        half = self.adversary.act(td[:n].clone(), deterministic)
        for key in half.keys():
            if key not in td.keys():
                td[key] = torch.cat([half[key], half[key]])
        return td

    def rewards(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """The adversary's view of a ``[lanes, K]`` batch: the regret ``[n, K, 1]`` of each
        pair and outer step, its reward (regret minus the change cost) and both J."""
        n, nxt = self.n, batch["next"]
        J = nxt["J"]
        J_max = nxt["J_max"] if "J_max" in nxt.keys() else J
        r = regret(J[:n], J_max[n:])
        return {"regret": r, "reward": r - nxt["cost"][:n], "J_protagonist": J[:n],
                "J_antagonist": J[n:], "J_antagonist_max": J_max[n:]}

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One PPO update of the adversary on the protagonist's half of ``batch``, rewarded
        by :meth:`rewards`."""
        out = self.rewards(batch)
        sub = batch[:self.n].clone()
        sub["next", "raw_reward"] = out["reward"]
        sub["next", "reward"] = out["reward"] * self.reward_scale
        metrics = self.adversary.update(sub)
        for key in ("regret", "J_protagonist", "J_antagonist", "J_antagonist_max"):
            metrics[key] = float(out[key].mean())
        return metrics

    def state_dict(self) -> dict:
        return {"adversary": self.adversary.state_dict(), "lanes": 2 * self.n,
                "roles": dict(ROLES)}

    def load_state_dict(self, state: dict) -> None:
        if int(state["lanes"]) != 2 * self.n:
            raise ValueError(f"trainer.lanes: {state['lanes']} in the checkpoint, {2 * self.n} "
                             f"requested")
        self.adversary.load_state_dict(state["adversary"])
