"""What a run's memory comes to, roughly, before anything is allocated: the inner learner's
replay buffer (TorchRL's ``LazyTensorStorage`` allocates it whole at its first write), its
networks with their gradients, Adam moments and targets, and the sub-envs. Each estimate
errs high; :func:`check` turns one into a ConfigError naming the fields that set it, before
any work, when it does not fit the machine."""

from __future__ import annotations

import itertools
import math
import os

from .._structured import ConfigError
from .config import SACConfig

#: Bytes per replay transition beyond its observations and action (reward, flags, the
#: collector's keys): an allowance, so that the estimate errs high.
TRANSITION_EXTRA = 64
ENV_BYTES = 2**20  # one sub-env's MuJoCo model, data and wrappers: an allowance
REACHER_DIMS = (10, 2)  # Reacher-v5's observation and action sizes
#: float32 copies of a trained network's weights at an update's peak: the weights, their
#: gradients, Adam's two moments and the update's temporaries (5 matches what a 2048-wide
#: SAC takes, measured); a target network is one more.
TRAINED_COPIES = 5
#: A learner's memory besides its buffer and networks (torch's kernels, the collector, the
#: env): an allowance.
LEARNER_BASE = 2**28
CRITICS = 2  # SAC's ensemble of Q-functions, each with its target


def env_dims(env_id: str | None) -> tuple[int, int]:
    """The observation and action sizes of a gymnasium env (None: Reacher's)."""
    if env_id is None:
        return REACHER_DIMS
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        return tuple(int(math.prod(s.shape or (1,))) for s in
                     (env.observation_space, env.action_space))
    finally:
        env.close()


def mlp_params(n_in: int, hidden, n_out: int) -> int:
    """Weights and biases of an MLP ``n_in -> hidden... -> n_out``."""
    sizes = [n_in, *hidden, n_out]
    return sum((a + 1) * b for a, b in itertools.pairwise(sizes))


def transition_bytes(obs: int, act: int) -> int:
    """One replay transition's bytes: observation, next observation, action (float32) and
    :data:`TRANSITION_EXTRA`."""
    return (2 * obs + act) * 4 + TRANSITION_EXTRA


def network_bytes(sac: SACConfig, obs: int, act: int) -> int:
    """A SAC learner's networks (actor, critics and their targets, HuRL's MC heuristic) at
    an update's peak, and a batch's forward and backward activations through them."""
    actor = mlp_params(obs, sac.actor_hidden, 2 * act)
    critic = mlp_params(obs + act, sac.critic_hidden, 1)
    params = TRAINED_COPIES * (actor + CRITICS * critic) + CRITICS * critic
    if sac.hurl.enabled:
        params += TRAINED_COPIES * mlp_params(obs, sac.hurl.mc_hidden, 1)
    # x3: the actor's pass, the critics' on the batch and on the next observations
    acts = 2 * 3 * sac.batch_size * (sum(sac.actor_hidden) + CRITICS * sum(sac.critic_hidden))
    return 4 * (params + acts)


def learner_bytes(sac: SACConfig, obs: int, act: int) -> tuple[int, list[str]]:
    """``(bytes, parts)`` of one SAC learner: its buffer, its networks and
    :data:`LEARNER_BASE`; ``parts`` names the fields behind each."""
    per = transition_bytes(obs, act)
    nets = network_bytes(sac, obs, act)
    parts = [f"sac.buffer_size={sac.buffer_size} transitions of about {per} bytes"]
    if nets > 2**28:
        parts.append(f"networks of about {nets / 2**30:.1f} GiB (sac.actor_hidden, "
                     f"sac.critic_hidden, sac.batch_size)")
    return sac.buffer_size * per + nets + LEARNER_BASE, parts


def machine_bytes() -> int | None:
    """What this process may still allocate: the least of the machine's physical memory, its
    cgroup's limit (``memory.max``) and its address-space limit (``ulimit -v``) less what it
    maps already; None when none can be read."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            text = f.read().strip()
        if text.isdigit():
            limits.append(int(text))
    except OSError:
        pass
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            limits.append(max(0, soft - mapped_bytes()))
    except (ImportError, OSError, ValueError):
        pass
    return min(limits) if limits else None


def mapped_bytes() -> int:
    """This process's address space now (``VmSize``; 0 where /proc is absent)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def check(need: int, what: str, lower: str, available: int | None = None) -> None:
    """A ConfigError when ``need`` bytes exceed 90% of ``available`` (default:
    :func:`machine_bytes`); ``what`` says how the estimate was formed, ``lower`` which fields to lower."""
    if available is None:
        available = machine_bytes()
        if available is None:
            return
    if need > 0.9 * available:
        raise ConfigError([f"memory: the run needs about {need / 2**30:.1f} GiB ({what}) and "
                           f"this process may use {available / 2**30:.1f} GiB; lower {lower}"])


def check_sac_run(run, available: int | None = None) -> None:
    """:func:`check` of a stand-alone inner run (``inner.run_config.SACRunConfig``)."""
    obs, act = env_dims(run.env.id)
    need, parts = learner_bytes(run.sac, obs, act)
    need += run.sac.num_envs * ENV_BYTES
    check(need, " and ".join([*parts, f"{run.sac.num_envs} sub-envs"]),
          "sac.buffer_size or sac.num_envs, or the fields the estimate names", available)
