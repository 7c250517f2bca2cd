"""One SAC learner serving the lanes of a lane group: :class:`SACLanes`."""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from ..envs import make_reacher_env, set_targets
from ..inner.evaluation import first_episode_mask
from ..upper import J_ESTIMATORS


class SACLanes:
    """One SAC learner serving ``num_lanes`` lanes: sub-envs ``i*e .. i*e+e-1`` of its
    training env belong to lane i (``e = learner.cfg.num_envs // num_lanes``).

    Each lane group of a run is one ``SACLanes`` (``inner.lane_groups``: one group is one
    goal-conditioned SAC for all lanes, Reacher's observation holding the target; as many
    groups as lanes is one SAC per lane).

    Reproducibility: the training env is re-seeded at every ``configure`` and the
    evaluation env before every evaluation, from ``seed`` and a counter that the
    state dict keeps, so a resumed run replays the same episodes.

    Args:
        learner: a ``bilevel_torchrl.inner.SACLearner`` on ConfigurableReacher.
        reacher_cfg: the ReacherConfig of its envs (for the evaluation env).
        num_lanes: lanes served.
        eval_episodes: deterministic episodes behind each J.
        seed: base seed of the re-seeding.
        include_buffer: keep the replay buffer in ``state_dict`` (exact resume).
        j_estimator: what an evaluation episode contributes to J: "undiscounted" (its
            return, the sum of its rewards) or "discounted" (sum_t gamma^t r_t with the
            learner's ``gamma``: seed 000's J = mu0^T V, estimated from mu0's episodes).
        make_eval_env: ``make_eval_env(num_envs)``, the evaluation env of J without
            realization noise; None: ConfigurableReacher of ``reacher_cfg`` (noise off).
        set_config: ``set_config(env, values [n, d])`` of that env; None: Reacher's
            ``set_targets``.
        score_gae_lambda: GAE's lambda in the positive value loss (:meth:`scores_at`), 0.95
            as in the PLR papers.

    Any configuration space: the learner's ``config_dim`` d is the size of a lane's
    configuration (2: Reacher's target; a ``ConfigSpace``'s parameters with
    ``SACLearner.for_gym(..., space=...)`` and a ``make_eval_env`` over the same space).
    """

    def __init__(self, learner, reacher_cfg, num_lanes: int, eval_episodes: int = 2,
                 seed: int = 0, include_buffer: bool = True, max_eval_envs: int = 64,
                 j_estimator: str = "undiscounted", make_eval_env=None, set_config=None,
                 score_gae_lambda: float = 0.95):
        n = learner.cfg.num_envs
        if n % num_lanes:
            raise ValueError(f"num_envs: {n} sub-envs cannot be split over {num_lanes} lanes")
        if j_estimator not in J_ESTIMATORS:
            raise ValueError(f"j_estimator: must be one of {J_ESTIMATORS}, got {j_estimator!r}")
        self.j_estimator = j_estimator
        self.score_gae_lambda = float(score_gae_lambda)
        self.learner, self.num_lanes = learner, num_lanes
        self.per_lane = n // num_lanes
        self.eval_episodes, self.seed = eval_episodes, int(seed)
        self.include_buffer = include_buffer
        self.reacher_cfg = reacher_cfg
        self.max_eval_envs = max_eval_envs
        self._eval_env = None
        if make_eval_env is None:
            def make_eval_env(num_envs):
                return make_reacher_env(dataclasses.replace(reacher_cfg, config_noise=0.0),
                                        num_envs=num_envs, device=learner.device)
        self._make_eval_env = make_eval_env
        self._set_config = set_config or set_targets
        self.dim = int(getattr(learner, "config_dim", 2))
        self.configures = 0
        self.evaluations = 0
        self._warnings = 0
        self.targets = torch.zeros(num_lanes, self.dim)

    def configure(self, targets: Tensor) -> Tensor:
        d = self.dim
        targets = torch.as_tensor(targets, dtype=torch.float32).reshape(self.num_lanes, d)
        self.learner.env.set_seed(self.seed + 7919 * (self.configures + 1))
        real = self.learner.configure(targets.repeat_interleave(self.per_lane, 0))
        self.configures += 1
        self.targets = torch.as_tensor(real, dtype=torch.float32).reshape(
            self.num_lanes, self.per_lane, d)[:, 0].clone()
        return self.targets.clone()

    def train(self, frames: int, should_stop=None) -> dict:
        """``frames`` inner frames per lane (fewer if ``should_stop()`` turns true: the
        learner then returns after its current update); ``lane_frames`` says how many ran,
        ``mujoco_warnings`` counts MuJoCo's new instability warnings."""
        n = self.learner.cfg.num_envs
        out = self.learner.train(frames * n, should_stop=should_stop)
        out["lane_frames"] = min(frames, out["frames"] // n)
        base = self.learner.env.base_env
        if hasattr(base, "mujoco_warnings"):
            total = base.mujoco_warnings()
            out["mujoco_warnings"] = total - self._warnings
            self._warnings = total
        return out

    def evaluate(self) -> Tensor:
        """J of each lane at its realized target (the one ``configure`` returned)."""
        return self.evaluate_at(self.targets)

    def evaluate_stats(self) -> tuple[Tensor, Tensor]:
        """J of each lane at its realized target and its standard error, ``([L], [L])``."""
        return self.evaluate_at_stats(self.targets)

    def evaluate_at(self, targets: Tensor, episodes: int | None = None) -> Tensor:
        """J at each target ``[n, d]``: the mean over ``episodes`` (default ``eval_episodes``)
        deterministic episodes (:meth:`evaluate_at_stats`)."""
        return self.evaluate_at_stats(targets, episodes)[0]

    def evaluate_at_stats(self, targets: Tensor, episodes: int | None = None
                          ) -> tuple[Tensor, Tensor]:
        """J at each target ``[n, d]`` and its standard error over the episodes, ``([n], [n])``.

        Each of ``episodes`` (default ``eval_episodes``) deterministic episodes starts from
        the start-state distribution mu0 and contributes its return up to its end (its first
        termination, or the time limit) (``j_estimator``
        "undiscounted") or its discounted return under the learner's gamma ("discounted");
        J is their mean, the standard error their sample std / sqrt(episodes) (NaN for one
        episode). The targets are used exactly: the evaluation env has no realization noise
        (a realized target is evaluated as realized, not perturbed a second time)."""
        out = self.scores_at(targets, episodes, with_scores=False)
        return out["J"], out["J_stderr"]

    def evaluate_scores(self) -> dict[str, Tensor]:
        """:meth:`scores_at` the lanes' realized targets."""
        return self.scores_at(self.targets)

    @torch.no_grad()
    def scores_at(self, targets: Tensor, episodes: int | None = None,
                  with_scores: bool = True) -> dict[str, Tensor]:
        """J and its standard error at each target ``[n, d]`` (:meth:`evaluate_at_stats`),
        and, from the same episodes, what the teachers score a configuration by
        (``outer.teachers``), each ``[n]``:

        - ``positive_value_loss``: (1/T) sum_t max(A_t, 0), A_t the GAE advantage
          (lambda ``score_gae_lambda``) of the TD errors r_t + gamma V(s_{t+1}) - V(s_t),
          V(s) = min_i Q_i(s, mu(s)) the learner's critic at its mean action (PLR's score);
        - ``value_mean``: (1/T) sum_t V(s_t) and ``return_max``: the highest undiscounted
          episode return, from which a teacher forms MaxMC, R_max - value_mean;
        - ``success_rate``: the share of episodes within ``success_radius`` of the target
          at their last step (goal tasks: a learner with a ``distance_fn``).

        The means run over each episode's own steps (up to its first end) and then over the
        episodes."""
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        episodes = self.eval_episodes if episodes is None else int(episodes)
        targets = torch.as_tensor(targets, dtype=torch.float32).reshape(-1, self.dim)
        todo = targets.repeat_interleave(episodes, 0)
        E = min(len(todo), self.max_eval_envs)
        if self._eval_env is None or self._eval_env.batch_size[0] != E:
            if self._eval_env is not None:
                self._eval_env.close()
            self._eval_env = self._make_eval_env(E)
        env, T = self._eval_env, self.learner.max_episode_steps
        parts: dict[str, list[Tensor]] = {}
        for i in range(0, len(todo), E):
            chunk = todo[i:i + E]
            pad = E - len(chunk)
            if pad:
                chunk = torch.cat([chunk, chunk[-1:].expand(pad, self.dim)])
            self._set_config(env, chunk)
            self.evaluations += 1
            env.set_seed(self.seed + 104729 + 7919 * self.evaluations)
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                td = env.rollout(T, self.learner.actor, break_when_any_done=False)
            r = td.get(("next", "reward")).reshape(E, T).cpu().double()
            # One episode each: an env that terminates (a fallen Hopper) is reset by the
            # rollout and goes on, and the rewards after its first end are not this episode's.
            done = td.get(("next", "done")).reshape(E, T).cpu()
            mask = first_episode_mask(done)
            r = r * mask
            ret = (r * self.learner.cfg.gamma ** torch.arange(T, dtype=torch.float64)).sum(-1) \
                if self.j_estimator == "discounted" else r.sum(-1)
            per = {"J": ret}
            if with_scores:
                per.update(self._episode_scores(td, r, done, mask))
            for k, val in per.items():
                parts.setdefault(k, []).append(val[:E - pad] if pad else val)
        per = {k: torch.cat(v).reshape(-1, episodes) for k, v in parts.items()}
        J = per.pop("J")
        stderr = J.std(-1) / episodes ** 0.5 if episodes > 1 else torch.full(
            (J.shape[0],), float("nan"), dtype=J.dtype)
        out = {"J": J.mean(-1).float(), "J_stderr": stderr.float(),
               "J_max": J.amax(-1).float()}  # the best episode of the same estimator (PAIRED)
        if "return_max" in per:
            out["return_max"] = per.pop("return_max").amax(-1).float()
        out.update({k: val.mean(-1).float() for k, val in per.items()})
        return out

    def _episode_scores(self, td, r: Tensor, done: Tensor, mask: Tensor) -> dict[str, Tensor]:
        """Per-episode PVL, mean V, return and success of one evaluation rollout ``[E, T]``."""
        E, T = r.shape
        learner, gamma = self.learner, float(self.learner.cfg.gamma)
        obs = td.get("observation").reshape(E * T, -1)
        nxt = td.get(("next", "observation")).reshape(E * T, -1)
        V = learner.value(obs).reshape(E, T).cpu().double()
        V_next = learner.value(nxt).reshape(E, T).cpu().double()
        term = td.get(("next", "terminated")).reshape(E, T).cpu().double() \
            if ("next", "terminated") in td.keys(True) else torch.zeros(E, T, dtype=torch.float64)
        delta = r + gamma * (1.0 - term) * V_next - V
        A = torch.zeros(E, dtype=torch.float64)
        adv = torch.zeros(E, T, dtype=torch.float64)
        for t in reversed(range(T)):  # the episode's own steps: its end stops the recursion
            A = delta[:, t] + gamma * self.score_gae_lambda * (~done[:, t]).double() * A
            adv[:, t] = A
        m = mask.double()
        steps = m.sum(-1).clamp(min=1.0)
        out = {"positive_value_loss": (adv.clamp(min=0.0) * m).sum(-1) / steps,
               "value_mean": (V * m).sum(-1) / steps,
               "return_max": r.sum(-1)}
        dist_fn = getattr(learner, "distance_fn", None)
        if dist_fn is not None:
            ok = dist_fn(td.get(("next", "observation")).reshape(E, T, -1)).reshape(E, T).cpu() \
                <= learner.success_radius
            last = torch.where(done.any(-1), done.long().argmax(-1),
                               torch.full((E,), T - 1, dtype=torch.long))
            out["success_rate"] = ok.gather(-1, last.unsqueeze(-1)).squeeze(-1).double()
        return out

    def learner_state(self) -> dict:
        """The learner's own state (weights, optimizers, replay buffer, frame counters), without
        the lanes' re-seeding counters: what ``upper.inner_reset: per_episode`` restores."""
        return self.learner.state_dict(include_buffer=True)

    def load_learner_state(self, state: dict) -> None:
        """Restore a :meth:`learner_state`; the re-seeding counters go on (fresh episodes)."""
        self.learner.load_state_dict(state)

    def state_dict(self) -> dict:
        return {"learner": self.learner.state_dict(include_buffer=self.include_buffer),
                "configures": self.configures, "evaluations": self.evaluations,
                "targets": self.targets}

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_state_dict(state["learner"])
        self.configures = int(state["configures"])
        self.evaluations = int(state["evaluations"])
        self.targets = state["targets"].clone()

    def close(self) -> None:
        """Close the evaluation env and the learner's collector and envs."""
        if self._eval_env is not None and not self._eval_env.is_closed:
            self._eval_env.close()
        self.learner.close()
