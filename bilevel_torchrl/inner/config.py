"""Typed configs of the inner (lower-level) learner.

Time units: an *inner frame* is one env step of one sub-env; an *update* is
one gradient step of critics, actor and temperature on one sampled batch.
Every field is checked in ``__post_init__``: a bad value raises
``ValueError`` naming the field and the value, before any work starts.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from .. import _validate as _v
from .._structured import load_section

HEURISTICS = ("zero", "distance", "mc", "prev_critic")
SCHEDULES = ("constant", "tanh", "linear", "exp")
BACKENDS = ("torchrl", "fused")
ACTIVATIONS = ("relu", "tanh", "elu")
LOSS_FUNCTIONS = ("l2", "smooth_l1", "l1")


def _err(name: str, value: Any, what: str) -> ValueError:
    return ValueError(f"{name}: {what}, got {value!r}")


# Field checks: the shared validators, with the field's name as given.
def _real(name: str, v: Any) -> float:
    return _v.real(name, v)


def _int(name: str, v: Any, lo: int | None = None, hi: int = _v.MAX_COUNT) -> int:
    return _v.integer(name, v, lo, hi)


def _positive(name: str, v: Any) -> float:
    return _v.real(name, v, low=0.0, low_open=True)


def _choice(name: str, v: Any, options: tuple[str, ...]) -> str:
    return _v.choice(name, v, options)


def _hidden(name: str, v: Any) -> tuple[int, ...]:
    return _v.layers(name, v)


@dataclass
class HuRLConfig:
    """Heuristic-guided reinforcement learning (HuRL) options.

    The learner trains on the reshaped MDP: reward
    ``r~ = r + (1 - lam) * gamma * h(s') * (1 - terminated)`` and discount
    ``lam * gamma``. The reshaping is applied to each sampled batch, so the
    replay buffer keeps raw rewards and ``lam`` can change at any time.
    ``lam = 1`` is plain SAC.
    """

    enabled: bool = False
    """Apply the reshaping. When False every other field is ignored (plain SAC)."""
    heuristic: str = "zero"
    """h(s): ``zero``; ``distance`` (sparse Reacher: ``-1[d > radius] - distance_scale * d``);
    ``mc`` (an MLP fitted to discounted returns of offline trajectories, see ``mc_path``);
    ``prev_critic`` (h(s) = V_prev(s) of the critic of the previous configuration,
    snapshot taken at each ``configure``; zero before the first one; a heuristic without
    the improvability guarantee: seed 001's Prop. 4.5 does not apply to it, and it can
    overestimate)."""
    lam0: float = 0.9
    """Initial mixing coefficient lam_1, in [0, 1]."""
    schedule: str = "constant"
    """How lam moves from ``lam0`` to 1: ``constant`` (lam = lam0), ``tanh`` (the seed's
    lam_n = lam0 + (1 - lam0) c_w tanh(w (n - 1))), ``linear``, ``exp``."""
    alpha: float = 1.0
    """Rate of the schedule: lam reaches 1 (tanh, linear) or is within 1% of the gap
    (exp) at iteration n = alpha * num_iters. Larger alpha is slower; the seed uses
    1e-5 (lam ~ 1 at once), 1 and 1e5 (lam ~ lam0 throughout)."""
    num_iters: int = 100
    """N of the schedule: the number of iterations it is laid out over."""
    iter_frames: int = 1000
    """Inner frames per schedule iteration: n = 1 + frames_in_phase // iter_frames."""
    tanh_constant: str = "arctanh"
    """w = C(0.99) / (alpha N - 1) with C = ``arctanh`` (default: makes lam_N = 1 at
    alpha = 1, the property the seed states) or ``arctan`` (the seed's printed symbol,
    which leaves lam_N = lam0 + 0.66 (1 - lam0))."""
    reset_on_configure: bool = True
    """Restart the schedule (n = 1) at each ``configure``: each inner phase is a new
    reshaped problem warm-started from the last one."""
    distance_scale: float = 100.0
    """Slope of the distance heuristic (the seed: h = r - 100 ||e(s) - g(s)||)."""
    mc_path: str | None = None
    """Offline data file (``scripts/collect_offline.py``) for the ``mc`` heuristic; the
    gamma it records must equal ``sac.gamma`` (checked before training starts)."""
    mc_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the Monte-Carlo regression MLP (the seed: (256, 256))."""
    mc_activation: str = "relu"
    """Hidden activation of the Monte-Carlo regression MLP: relu, tanh or elu (seed 001's
    Table 3: every net tanh)."""
    mc_epochs: int = 30
    """Epochs of the Monte-Carlo regression (the seed: 30, Adam 1e-3, minibatch 128)."""
    mc_lr: float = 1e-3
    """Adam step size of the Monte-Carlo regression."""
    mc_batch_size: int = 128
    """Minibatch size of the Monte-Carlo regression."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise _err("hurl.enabled", self.enabled, "must be a bool")
        _choice("hurl.heuristic", self.heuristic, HEURISTICS)
        lam0 = _real("hurl.lam0", self.lam0)
        if not 0.0 <= lam0 <= 1.0:
            raise _err("hurl.lam0", self.lam0, "must be in [0, 1]")
        _choice("hurl.schedule", self.schedule, SCHEDULES)
        _positive("hurl.alpha", self.alpha)
        self.num_iters = _int("hurl.num_iters", self.num_iters, 1)
        self.iter_frames = _int("hurl.iter_frames", self.iter_frames, 1)
        _choice("hurl.tanh_constant", self.tanh_constant, ("arctanh", "arctan"))
        if not isinstance(self.reset_on_configure, bool):
            raise _err("hurl.reset_on_configure", self.reset_on_configure, "must be a bool")
        x = _real("hurl.distance_scale", self.distance_scale)
        if x < 0 or math.isinf(x):
            raise _err("hurl.distance_scale", self.distance_scale, "must be finite and >= 0")
        if self.enabled and self.heuristic == "mc" and not self.mc_path:
            raise _err("hurl.mc_path", self.mc_path, "must name an offline data file for mc")
        self.mc_hidden = _hidden("hurl.mc_hidden", self.mc_hidden)
        _choice("hurl.mc_activation", self.mc_activation, ACTIVATIONS)
        self.mc_epochs = _int("hurl.mc_epochs", self.mc_epochs, 1, _v.MAX_EPOCHS)
        _v.learning_rate("hurl.mc_lr", self.mc_lr)
        self.mc_batch_size = _int("hurl.mc_batch_size", self.mc_batch_size, 1, _v.MAX_BATCH)


@dataclass
class SACConfig:
    """Soft actor-critic learner settings (Haarnoja et al. 2018, the v2 form).

    Defaults match Stable-Baselines3's SAC where both have the setting
    ((256, 256) nets, lr 3e-4, batch 256, tau 0.005, gamma 0.99, one update per
    frame, automatic temperature with target entropy -dim(A)).
    """

    seed: int = 0
    """Seeds torch, the env and the replay sampler (in ``SACLearner.__init__``, one place)."""
    device: str = "cpu"
    """Torch device of nets, buffer and updates: ``cpu``, ``cuda``, ``cuda:N`` or ``auto``
    (CUDA when present)."""
    num_envs: int = 1
    """Sub-envs stepped together; one collector step yields ``num_envs`` frames."""
    actor_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the TanhNormal actor's MLP."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of each of the two Q networks."""
    activation: str = "relu"
    """Hidden activation of all nets: relu, tanh or elu."""
    gamma: float = 0.99
    """Discount of the original MDP, in [0, 1). HuRL trains with lam * gamma."""
    tau: float = 0.005
    """Polyak step of the target critics: target <- (1 - tau) target + tau online."""
    actor_lr: float = 3e-4
    """Adam step size of the actor."""
    critic_lr: float = 3e-4
    """Adam step size of the critics."""
    alpha_lr: float = 3e-4
    """Adam step size of log(alpha), the entropy temperature."""
    alpha_init: float = 1.0
    """Initial entropy temperature alpha."""
    fixed_alpha: bool = False
    """Keep alpha at ``alpha_init`` instead of tuning it to the target entropy."""
    target_entropy: float | str = "auto"
    """Target policy entropy; ``auto`` is -dim(A)."""
    loss_function: str = "l2"
    """Critic regression loss: l2 (as SB3 and the paper), smooth_l1 or l1."""
    batch_size: int = 256
    """Transitions per update."""
    buffer_size: int = 1_000_000
    """Replay capacity in frames (LazyTensorStorage, on ``device``)."""
    init_random_frames: int = 100
    """Frames of uniform random actions before the policy acts and updates start."""
    frames_per_batch: int = 50
    """Frames per collector iteration; ``utd_ratio * frames_per_batch`` updates follow it."""
    utd_ratio: float = 1.0
    """Updates per frame (update-to-data ratio); fractional values accumulate exactly.
    Ignored when ``updates_per_batch`` is set."""
    updates_per_batch: int | None = None
    """Updates after each collector batch, whatever its size (replaces ``utd_ratio``);
    None: ``utd_ratio`` per frame. Seed 001's iteration (Garage's SAC) is one batch of
    ``frames_per_batch = 10000`` frames, then 1024 updates: ``updates_per_batch: 1024``."""
    backend: str = "fused"
    """Update path: ``torchrl`` (SACLoss + SoftUpdate, the reference) or ``fused`` (both
    critics in batched weights via baddbmm, fused Adam, foreach Polyak; same math)."""
    eval_episodes: int = 10
    """Episodes of a default ``evaluate`` call (deterministic actions)."""
    nonfinite: str = "raise"
    """A NaN or inf loss: ``raise`` (stop; the nested trainer keeps its last good checkpoint)
    or ``skip`` (drop that update and count it in ``skipped_updates``)."""
    num_threads: int = 0
    """torch intra-op threads; 0 keeps torch's default."""
    hurl: HuRLConfig = field(default_factory=HuRLConfig)
    """HuRL reshaping options; disabled by default."""

    def __post_init__(self) -> None:
        if isinstance(self.hurl, dict):
            self.hurl = HuRLConfig(**self.hurl)
        elif not isinstance(self.hurl, HuRLConfig):
            raise _err("hurl", self.hurl, "must be a HuRLConfig or a dict of its fields")
        self.seed = _int("seed", self.seed, 0)
        if not isinstance(self.device, str) or not (
            self.device in ("cpu", "cuda", "auto") or self.device.startswith("cuda:")
        ):
            raise _err("device", self.device, "must be cpu, cuda, cuda:N or auto")
        self.num_envs = _int("num_envs", self.num_envs, 1, _v.MAX_BATCH)
        self.actor_hidden = _hidden("actor_hidden", self.actor_hidden)
        self.critic_hidden = _hidden("critic_hidden", self.critic_hidden)
        _choice("activation", self.activation, ACTIVATIONS)
        g = _real("gamma", self.gamma)
        if not 0.0 <= g < 1.0:
            raise _err("gamma", self.gamma, "must be in [0, 1)")
        t = _real("tau", self.tau)
        if not 0.0 < t <= 1.0:
            raise _err("tau", self.tau, "must be in (0, 1]")
        for name in ("actor_lr", "critic_lr", "alpha_lr"):
            _v.learning_rate(name, getattr(self, name))
        _positive("alpha_init", self.alpha_init)
        if not isinstance(self.fixed_alpha, bool):
            raise _err("fixed_alpha", self.fixed_alpha, "must be a bool")
        if isinstance(self.target_entropy, str):
            if self.target_entropy != "auto":
                raise _err("target_entropy", self.target_entropy, "must be 'auto' or a number")
        else:
            _real("target_entropy", self.target_entropy)
        _choice("loss_function", self.loss_function, LOSS_FUNCTIONS)
        self.batch_size = _int("batch_size", self.batch_size, 1, _v.MAX_BATCH)
        self.buffer_size = _int("buffer_size", self.buffer_size, 1)
        self.init_random_frames = _int("init_random_frames", self.init_random_frames, 0)
        self.frames_per_batch = _int("frames_per_batch", self.frames_per_batch, 1)
        if self.frames_per_batch % self.num_envs:
            raise _err(
                "frames_per_batch",
                self.frames_per_batch,
                f"must be a multiple of num_envs={self.num_envs}",
            )
        u = _real("utd_ratio", self.utd_ratio)
        if not u >= 0 or math.isinf(u):
            raise _err("utd_ratio", self.utd_ratio, "must be finite and >= 0")
        if self.updates_per_batch is not None:
            self.updates_per_batch = _int("updates_per_batch", self.updates_per_batch, 0,
                                         _v.MAX_BATCH)
        _choice("backend", self.backend, BACKENDS)
        self.eval_episodes = _int("eval_episodes", self.eval_episodes, 1, _v.MAX_EPISODES)
        _choice("nonfinite", self.nonfinite, ("raise", "skip"))
        self.num_threads = _int("num_threads", self.num_threads, 0, _v.MAX_THREADS)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (checkpoints, TensorBoard hparams)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SACConfig:
        """Build from a (possibly Hydra) mapping through its OmegaConf schema; raises
        ``ConfigError`` (a ValueError) listing every bad or unknown field."""
        return load_section(cls, "sac", d)
