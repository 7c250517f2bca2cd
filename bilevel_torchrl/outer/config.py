"""Typed config of the PPO configurator (the upper-level learner).

Time units: an *outer step* k is one configuration change followed by an inner
phase; an *outer episode* is K outer steps; an *outer iteration* is one PPO
update over a batch of lanes x K outer steps.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import _validate as v

PPO_ACTIONS = ("continuous", "grid")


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

    final_log_std: float | None = None
    """An exploration schedule: the learned log std is capped, the cap moving linearly from
    ``init_log_std`` at the first update to this value at update ``anneal_updates`` and
    staying there (the policy can still lower its std on its own). null: no cap."""

    anneal_updates: int = 0
    """Updates (outer iterations) over which the cap moves to ``final_log_std``; with
    ``final_log_std`` set it must be >= 1."""

    action: str = "continuous"
    """continuous: a TanhNormal over [-max_shift, max_shift]^d; grid: a categorical over
    the 3^d moves {-max_shift, 0, max_shift}^d (the grid oracle's lattice; d <= 4), whose
    probabilities can settle on one move where a Gaussian keeps paying for its spread.
    The ``*_log_std`` and ``state_std`` fields are the continuous head's."""

    grid_stay_prob: float | None = None
    """With ``action: grid``, the initial policy's probability of staying put (move 0), the
    other moves sharing the rest evenly, in every state (the policy head starts near
    constant), as the Gaussian head starts at its mean 0; null: the MLP's own start
    (about uniform over the 3^d moves)."""

    state_std: bool = False
    """true: the log std is a second head of the policy's MLP (``init_log_std`` plus an
    output that starts at 0), so it can differ between outer steps and move as fast as
    the mean; false: one learned log std per action dimension, the same in every state."""

    def __post_init__(self):
        o = "PPOConfig"
        self.hidden = v.layers(f"{o}.hidden", self.hidden)
        self.lr = v.learning_rate(f"{o}.lr", self.lr)
        self.gae_lambda = v.real(f"{o}.gae_lambda", self.gae_lambda, low=0.0, high=1.0)
        self.clip_epsilon = v.real(f"{o}.clip_epsilon", self.clip_epsilon, low=0.0, low_open=True)
        self.epochs = v.integer(f"{o}.epochs", self.epochs, 1, v.MAX_EPOCHS)
        self.minibatch_size = v.integer(f"{o}.minibatch_size", self.minibatch_size, 1,
                                        v.MAX_BATCH)
        self.entropy_coeff = v.real(f"{o}.entropy_coeff", self.entropy_coeff, low=0.0)
        self.critic_coeff = v.real(f"{o}.critic_coeff", self.critic_coeff, low=0.0)
        self.max_grad_norm = v.real(f"{o}.max_grad_norm", self.max_grad_norm, low=0.0,
                                    low_open=True)
        self.normalize_advantage = v.boolean(f"{o}.normalize_advantage", self.normalize_advantage)
        self.init_log_std = v.real(f"{o}.init_log_std", self.init_log_std, low=-10.0, high=2.0)
        if self.final_log_std is not None:
            self.final_log_std = v.real("ppo.final_log_std", self.final_log_std, low=-10.0,
                                        high=self.init_log_std)
        self.anneal_updates = v.integer("ppo.anneal_updates", self.anneal_updates, 0)
        self.state_std = v.boolean("ppo.state_std", self.state_std)
        self.action = v.choice("ppo.action", self.action, PPO_ACTIONS)
        if self.grid_stay_prob is not None:
            self.grid_stay_prob = v.real("ppo.grid_stay_prob", self.grid_stay_prob, low=0.0,
                                         high=1.0, low_open=True, high_open=True)
            if self.action != "grid":
                raise ValueError(f"ppo.grid_stay_prob: the grid head's (ppo.action: grid), "
                                 f"got {self.grid_stay_prob} with ppo.action {self.action!r}")
        if self.action == "grid":  # the Gaussian head's fields would be read by nothing
            for name, off in (("state_std", False), ("final_log_std", None)):
                if getattr(self, name) != off:
                    raise ValueError(f"ppo.{name}: the TanhNormal head's (ppo.action: "
                                     f"continuous), got {getattr(self, name)!r} with "
                                     f"ppo.action 'grid'")
        if self.final_log_std is not None and self.anneal_updates < 1:
            raise ValueError(f"ppo.anneal_updates: must be >= 1 with ppo.final_log_std set, "
                             f"got {self.anneal_updates}")


TEACHER_SCORES = ("positive_value_loss", "max_mc", "learnability")


@dataclass
class TeacherConfig:
    """The teachers (``trainer.configurator``: domain_randomization, plr, robust_plr, accel):
    each outer step they place every lane's configuration themselves (``outer.teachers``).
    The buffer fields are PLR's (Jiang et al. 2021), used by plr, robust_plr and accel."""

    capacity: int = 64
    """Configurations the level buffer holds; a new one replaces the lowest-scored when full
    and its score is higher."""

    replay_prob: float = 0.5
    """p: the chance that an outer step replays configurations from the buffer (once it is
    ``min_fill`` full) rather than drawing new ones; one draw for all lanes of the step."""

    temperature: float = 0.1
    """beta of the rank prioritization P_S(i) = h(S_i)^(1/beta) / sum_j h(S_j)^(1/beta),
    h(S) = 1 / rank(S)."""

    staleness_coef: float = 0.1
    """rho: the replay distribution is (1 - rho) P_S + rho P_C, P_C(i) proportional to
    c - C_i (placements since configuration i was last placed)."""

    min_fill: float = 0.5
    """Share of ``capacity`` the buffer holds before replay starts (before: new ones)."""

    score: str = "positive_value_loss"
    """How a configuration is scored, from the lower level's ``InnerResult.scores``:
    "positive_value_loss" (PLR's), "max_mc" (R_max - mean V, R_max the best return seen
    there), "learnability" (p (1 - p), p the success rate: goal tasks such as sparse
    Reacher)."""

    edit_shift: list[float] | None = None
    """ACCEL's edit: a shift drawn uniformly in [-edit_shift, edit_shift] per dimension
    (clipped into the box); null: the configuration step ``upper.max_shift``."""

    dr_low: list[float] | None = None
    """Domain randomization's uniform distribution: [dr_low, dr_high] (null: the box's
    bounds), inside the box. PLR, robust PLR and ACCEL draw new configurations from it too."""

    dr_high: list[float] | None = None
    """Upper corner of that distribution (null: the box's)."""

    def __post_init__(self):
        o = "teacher"
        self.capacity = v.integer(f"{o}.capacity", self.capacity, 1, v.MAX_BATCH)
        self.replay_prob = v.real(f"{o}.replay_prob", self.replay_prob, low=0.0, high=1.0)
        self.temperature = v.real(f"{o}.temperature", self.temperature, low=0.0, low_open=True)
        self.staleness_coef = v.real(f"{o}.staleness_coef", self.staleness_coef, low=0.0,
                                     high=1.0)
        self.min_fill = v.real(f"{o}.min_fill", self.min_fill, low=0.0, high=1.0)
        self.score = v.choice(f"{o}.score", self.score, TEACHER_SCORES)
        for name in ("edit_shift", "dr_low", "dr_high"):
            val = getattr(self, name)
            if val is not None:
                setattr(self, name, [v.real(f"{o}.{name}", float(x)) for x in val])
        if self.edit_shift is not None and any(x <= 0 for x in self.edit_shift):
            raise ValueError(f"{o}.edit_shift: must be > 0 per dimension, got {self.edit_shift}")
        if (self.dr_low is None) != (self.dr_high is None):
            raise ValueError(f"{o}.dr_low, {o}.dr_high: give both or neither, got "
                             f"{self.dr_low} and {self.dr_high}")
