"""Where the lower level runs: lane groups behind one call per outer step.

A *lane group* owns one lower level (one inner learner, or oracles) serving
``lanes / G`` lanes. An *executor* holds the G groups and makes each outer step
one call to all of them: configure the requested targets, run the inner phase,
evaluate J; it returns an :class:`InnerResult`. Nothing else crosses between the
driver (the nested trainer) and the groups: targets go down, realized targets,
J and a few scalars come up.

    SerialExecutor   the groups in this process, one after another (the default)
    RayExecutor      one Ray actor per group, all groups of a step at once; a
                     local Ray, or a cluster (``ray.address``)

Each group owns its random streams (torch, NumPy, Python): a group's calls run
under its own RNG state, swapped in and out, so that a group computes the same
numbers in this process or in an actor, and the driver's streams (the
configurator's sampling) do not depend on where the groups run.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import inspect
import math
import os
import threading
import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from .checkpoint import CheckpointError, file_sha256, load_checkpoint, save_atomic
from .envs.config import INNER_RESETS
from .seeding import rng_state, seed_everything, set_rng_state


@dataclass
class InnerResult:
    """What the lower level returns for one outer step (all lanes, or one group's)."""

    targets: Tensor
    """Realized targets ``[lanes, 2]`` (after clipping and realization noise)."""

    J: Tensor | None
    """J of each lane's realized target ``[lanes]``; None when the phase was cut short."""

    frames: int
    """Inner frames per lane run by this call (the least over the groups)."""

    stopped: bool = False
    """A stop request ended the inner phase before ``frames`` reached the phase's length."""

    mujoco_warnings: int = 0
    """MuJoCo instability warnings raised during the phase (summed over the groups)."""

    metrics: dict[str, float] = field(default_factory=dict)
    """Inner scalars to log (losses, fps, ...): the mean over the groups."""

    timings: dict[str, float] = field(default_factory=dict)
    """Seconds a group spent configuring and training (``phase_s``) and evaluating J
    (``evaluate_s``): the slowest group's (the cost model of docs/scaling.md reads these)."""

    J_stderr: Tensor | None = None
    """Standard error of each lane's J over its evaluation episodes ``[lanes]`` (0 for a
    closed-form J, NaN for one episode); None when J is."""

    @staticmethod
    def merge(parts: list[InnerResult]) -> InnerResult:
        """One result from the groups' results, lanes laid out in group order."""
        metrics: dict[str, float] = {}
        for k in set().union(*(p.metrics for p in parts)):
            vals = [p.metrics[k] for p in parts if k in p.metrics]
            metrics[k] = sum(vals) / len(vals)
        stopped = any(p.stopped for p in parts)
        J_stderr = None if stopped or any(p.J_stderr is None for p in parts) else \
            torch.cat([p.J_stderr for p in parts])
        return InnerResult(
            targets=torch.cat([p.targets for p in parts]),
            J=None if stopped or any(p.J is None for p in parts) else torch.cat([p.J for p in parts]),
            frames=min(p.frames for p in parts), stopped=stopped,
            mujoco_warnings=sum(p.mujoco_warnings for p in parts), metrics=metrics,
            timings={k: max(p.timings.get(k, 0.0) for p in parts)
                     for k in set().union(*(p.timings for p in parts))},
            J_stderr=J_stderr)


class GroupFailure(RuntimeError):
    """A group's process died during a call (``groups`` lists their indices)."""

    def __init__(self, groups: list[int], cause: str):
        self.groups = groups
        super().__init__(f"lane group(s) {groups} failed: {cause}")


class LaneGroup:
    """One lower level serving ``num_lanes`` lanes, with its own random streams.

    Args:
        lanes: a :class:`~bilevel_torchrl.lanes.LaneOracle` (``configure``, ``train``,
            ``evaluate``, ``evaluate_at``; ``state_dict`` when it has state).
        index: the group's index g (its lanes are ``g * num_lanes ...``).
        rng: the group's RNG snapshot (:func:`~bilevel_torchrl.seeding.rng_state`);
            None takes the current global state.
        inner_reset: ``upper.inner_reset``: "none", or "per_episode": the learner's state
            now (weights, optimizers, replay buffer, frame counters) is kept as the group's
            initial state and reloaded at every :meth:`reset`; the random streams and the
            lanes' re-seeding counters go on, so each outer episode draws fresh episodes
            from the same start. The initial state is part of :meth:`state_dict`.
    """

    def __init__(self, lanes, index: int = 0, rng: dict | None = None,
                 inner_reset: str = "none"):
        if inner_reset not in INNER_RESETS:
            raise ValueError(f"inner_reset: must be one of {INNER_RESETS}, got {inner_reset!r}")
        self.lanes, self.index = lanes, index
        self.num_lanes = int(lanes.num_lanes)
        self._rng = rng_state() if rng is None else rng
        self.inner_reset = inner_reset
        self.initial = copy.deepcopy(_learner_state(lanes)) if inner_reset == "per_episode" \
            else None
        self._stop = threading.Event()
        self._stoppable = "should_stop" in inspect.signature(lanes.train).parameters
        self._episodes_kw = "episodes" in inspect.signature(lanes.evaluate_at).parameters \
            if hasattr(lanes, "evaluate_at") else False
        self.targets: Tensor | None = None

    @classmethod
    def build(cls, cfg, index: int) -> LaneGroup:
        """Group ``index`` of a validated ``BilevelConfig``, built in this process from
        ``trainer.seed + 1000 * index`` whatever the process (so serial and Ray agree)."""
        from .factory import make_lanes

        outer = rng_state()
        try:
            seed_everything(group_seed(cfg, index))
            lanes = make_lanes(cfg, index)
            return cls(lanes, index, rng_state(), inner_reset=cfg.upper.inner_reset)
        finally:
            set_rng_state(outer)

    @contextlib.contextmanager
    def _own_rng(self):
        outer = rng_state()
        set_rng_state(self._rng)
        try:
            yield
        finally:
            self._rng = rng_state()
            set_rng_state(outer)

    # ------------------------------------------------------------- one outer step
    def reset(self, targets: Tensor, with_J: bool) -> tuple[Tensor, Tensor | None]:
        """Configure the reset targets ``[l, 2]``; J of them when ``with_J``. With
        ``inner_reset="per_episode"`` the learner's initial state is reloaded first."""
        with self._own_rng():
            if self.initial is not None:
                self._restart()
            self.targets = _as_targets(self.lanes.configure(targets), self.num_lanes, targets.shape[-1])
            J = _as_J(self.lanes.evaluate(), self.num_lanes) if with_J else None
        return self.targets.clone(), J

    def step(self, targets: Tensor | None, frames: int) -> InnerResult:
        """Configure ``targets`` (None: go on with the current ones, finishing a phase a
        stop request cut short), train ``frames`` inner frames per lane, evaluate J."""
        t0 = time.perf_counter()
        with self._own_rng():
            if targets is not None:
                self.targets = _as_targets(self.lanes.configure(targets), self.num_lanes, targets.shape[-1])
            if self._stoppable:
                info = self.lanes.train(frames, should_stop=self._stop.is_set)
            else:
                info = self.lanes.train(frames)
            t1 = time.perf_counter()
            info = dict(info or {})
            ran = int(info.pop("lane_frames", frames))
            warnings = int(info.pop("mujoco_warnings", 0))
            metrics = {k: float(val) for k, val in info.items()
                       if isinstance(val, int | float) and not isinstance(val, bool)}
            stopped = ran < frames
            J, se = (None, None) if stopped else self._evaluate()
        timings = {"phase_s": t1 - t0, "evaluate_s": time.perf_counter() - t1}
        return InnerResult(self.targets.clone(), J, ran, stopped, warnings, metrics, timings,
                           J_stderr=se)

    def _evaluate(self) -> tuple[Tensor, Tensor]:
        """J at the realized targets and its standard error (0 where the lanes have no
        ``evaluate_stats``: a closed-form J)."""
        if hasattr(self.lanes, "evaluate_stats"):
            J, se = self.lanes.evaluate_stats()
            return _as_J(J, self.num_lanes), _as_J(se, self.num_lanes)
        return _as_J(self.lanes.evaluate(), self.num_lanes), torch.zeros(self.num_lanes)

    def restart(self) -> None:
        """Reload the learner's initial state (``inner_reset="per_episode"``; otherwise a
        no-op), as the next :meth:`reset` would; the random streams are not rewound."""
        if self.initial is not None:
            with self._own_rng():
                self._restart()

    def _restart(self) -> None:
        outer = rng_state()  # the learner's load sets the streams it saved: undo that
        try:
            _load_learner_state(self.lanes, copy.deepcopy(self.initial))
        finally:
            set_rng_state(outer)

    def evaluate_at(self, points: Tensor, episodes: int | None = None) -> Tensor:
        """J of this group's learner at ``points`` ``[n, 2]`` (no training)."""
        return self.evaluate_at_stats(points, episodes)[0]

    def evaluate_at_stats(self, points: Tensor, episodes: int | None = None
                          ) -> tuple[Tensor, Tensor]:
        """J of this group's learner at ``points`` ``[n, 2]`` and its standard error over the
        episodes (0 for lanes without ``evaluate_at_stats``: a closed-form J)."""
        with self._own_rng():
            kw = {"episodes": episodes} if self._episodes_kw and episodes is not None else {}
            if hasattr(self.lanes, "evaluate_at_stats"):
                J, se = self.lanes.evaluate_at_stats(points, **kw)
            else:
                J = self.lanes.evaluate_at(points, **kw)
                se = torch.zeros(len(points))
        return (torch.as_tensor(J, dtype=torch.float32).reshape(-1),
                torch.as_tensor(se, dtype=torch.float32).reshape(-1))

    def request_stop(self) -> None:
        self._stop.set()

    def clear_stop(self) -> None:
        self._stop.clear()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        lanes = self.lanes.state_dict() if hasattr(self.lanes, "state_dict") else {}
        return {"kind": "bilevel_torchrl.LaneGroup", "index": self.index,
                "num_lanes": self.num_lanes, "lanes": lanes, "rng": self._rng,
                "targets": self.targets, "initial": self.initial}

    def load_state_dict(self, state: dict) -> None:
        if int(state.get("num_lanes", self.num_lanes)) != self.num_lanes:
            raise CheckpointError(f"lane group {self.index}: the checkpoint's group serves "
                                  f"{state['num_lanes']} lanes, this one {self.num_lanes}")
        if state.get("lanes") and hasattr(self.lanes, "load_state_dict"):
            with self._own_rng():  # a learner's load may set the global streams
                self.lanes.load_state_dict(state["lanes"])
        self._rng = state["rng"]
        self.targets = state.get("targets")
        if self.initial is not None and state.get("initial") is not None:
            self.initial = state["initial"]  # the run's own start (inner_init may have moved)

    def save(self, path: str) -> str:
        """Write this group's state atomically to ``path``; returns the file's SHA-256."""
        save_atomic(self.state_dict(), path)
        return file_sha256(path)

    def load(self, path: str, sha256: str | None = None) -> None:
        """Load a file written by :meth:`save`, after checking its SHA-256 when given."""
        if sha256 is not None and file_sha256(path) != sha256:
            raise CheckpointError(f"{path}: SHA-256 differs from the one the run's checkpoint "
                                  f"lists; the group's file was changed or replaced")
        self.load_state_dict(load_checkpoint(path))

    def close(self) -> None:
        close = getattr(self.lanes, "close", None)
        if callable(close):
            close()


def _learner_state(lanes) -> dict:
    """The state ``inner_reset="per_episode"`` restores: the learner's own
    (``learner_state``) where the lanes have one, else their whole ``state_dict``."""
    if hasattr(lanes, "learner_state"):
        return lanes.learner_state()
    return lanes.state_dict() if hasattr(lanes, "state_dict") else {}


def _load_learner_state(lanes, state: dict) -> None:
    if hasattr(lanes, "load_learner_state"):
        lanes.load_learner_state(state)
    elif state and hasattr(lanes, "load_state_dict"):
        lanes.load_state_dict(state)


def group_seed(cfg, index: int) -> int:
    return cfg.trainer.seed + 1000 * index


def _as_targets(t, n: int, d: int) -> Tensor:
    """The realized configurations ``[n, d]`` a lower level returned, checked."""
    t = torch.as_tensor(t, dtype=torch.float32)
    if t.numel() != n * d or not bool(torch.isfinite(t).all()):
        raise ValueError(f"oracle.configure: must return {n} finite configurations [{n}, {d}], "
                         f"got {t.tolist()}")
    return t.reshape(n, d)


def _as_J(J, n: int) -> Tensor:
    return torch.as_tensor(J, dtype=torch.float32).reshape(n)


def split_targets(targets: Tensor, sizes: list[int]) -> list[Tensor]:
    if targets.ndim != 2 or targets.shape[0] != sum(sizes):
        raise ValueError(f"targets: expected shape [{sum(sizes)}, d], got {list(targets.shape)}")
    return list(torch.split(targets, sizes))


def reference_episodes(episodes: int, groups: int) -> int:
    """Episodes per group behind the grid reference: the groups share the work."""
    return max(1, math.ceil(episodes / groups))


def combine_stats(parts: list[tuple[Tensor, Tensor]]) -> tuple[Tensor, Tensor]:
    """The mean over G groups' ``(J, stderr)`` and its standard error,
    sqrt(sum_g stderr_g^2) / G (independent episodes)."""
    J = torch.stack([j for j, _ in parts])
    se = torch.stack([s for _, s in parts])
    return J.mean(0), se.pow(2).sum(0).sqrt() / len(parts)


def group_file(run_dir: str, index: int, tag: str) -> str:
    return os.path.join(run_dir, "groups", f"group{index:03d}_{tag}.pt")


# ===================================================================== executors
class SerialExecutor:
    """The lane groups in this process, one after another."""

    name = "serial"

    def __init__(self, groups: list[LaneGroup]):
        if not groups:
            raise ValueError("groups: need at least one lane group, got none")
        self.groups = list(groups)
        self.sizes = [g.num_lanes for g in self.groups]
        self.num_lanes = sum(self.sizes)

    @classmethod
    def from_config(cls, cfg) -> SerialExecutor:
        return cls([LaneGroup.build(cfg, g) for g in range(cfg.inner.lane_groups)])

    def reset(self, targets: Tensor, with_J: bool) -> tuple[Tensor, Tensor | None]:
        out = [g.reset(t, with_J) for g, t in zip(self.groups, split_targets(targets, self.sizes),
                                                   strict=True)]
        J = torch.cat([j for _, j in out]) if with_J else None
        return torch.cat([t for t, _ in out]), J

    def step(self, targets: Tensor | None, frames: int) -> InnerResult:
        parts = [None] * len(self.groups) if targets is None else split_targets(targets, self.sizes)
        return InnerResult.merge([g.step(t, frames) for g, t in zip(self.groups, parts,
                                                                     strict=True)])

    def evaluate_at(self, points: Tensor, episodes: int) -> Tensor:
        """J at ``points`` from every group's learner, each on its share of the episodes;
        the mean over the groups (one group: its learner's J)."""
        return self.evaluate_at_stats(points, episodes)[0]

    def evaluate_at_stats(self, points: Tensor, episodes: int) -> tuple[Tensor, Tensor]:
        """:meth:`evaluate_at` and the standard error of that mean (:func:`combine_stats`)."""
        e = reference_episodes(episodes, len(self.groups))
        return combine_stats([g.evaluate_at_stats(points, e) for g in self.groups])

    def request_stop(self) -> None:
        for g in self.groups:
            g.request_stop()

    def restart(self) -> None:
        """Every group reloads its initial learner (``inner_reset: per_episode``)."""
        for g in self.groups:
            g.restart()

    def save(self, run_dir: str, tag: str) -> list[dict]:
        return [{"file": os.path.relpath(path, run_dir), "sha256": g.save(path)}
                for g in self.groups for path in [group_file(run_dir, g.index, tag)]]

    def load(self, run_dir: str, entries: list[dict]) -> None:
        _check_entries(entries, len(self.groups))
        for g, e in zip(self.groups, entries, strict=True):
            g.load(os.path.join(run_dir, e["file"]), e["sha256"])

    def load_states(self, states: list[dict]) -> None:
        for g, s in zip(self.groups, states, strict=True):
            g.load_state_dict(s)

    def close(self) -> None:
        for g in self.groups:
            g.close()


def _check_entries(entries: list[dict], groups: int) -> None:
    if len(entries) != groups:
        raise CheckpointError(f"the checkpoint holds {len(entries)} lane group file(s), this run "
                              f"has inner.lane_groups={groups}")


class _GroupActor:
    """A lane group inside a Ray actor: built there from the run's config."""

    def __init__(self, config: dict, index: int, threads: int):
        from .config import load_config

        cfg = load_config(config)
        if threads:
            cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, num_threads=threads))
            torch.set_num_threads(threads)
        self.group = LaneGroup.build(cfg, index)

    def where(self) -> dict:
        """This actor's process id and Ray node id (where the group runs)."""
        import ray

        return {"pid": os.getpid(), "node": ray.get_runtime_context().get_node_id()}

    def reset(self, targets, with_J):
        return self.group.reset(targets, with_J)

    def step(self, targets, frames):
        return self.group.step(targets, frames)

    def evaluate_at(self, points, episodes):
        return self.group.evaluate_at(points, episodes)

    def evaluate_at_stats(self, points, episodes):
        return self.group.evaluate_at_stats(points, episodes)

    def restart(self) -> None:
        self.group.restart()

    def request_stop(self) -> None:
        self.group.request_stop()

    def save(self, path: str) -> str:
        return self.group.save(path)

    def load(self, path: str, sha256: str | None) -> None:
        self.group.load(path, sha256)

    def load_state_dict(self, state: dict) -> None:
        self.group.load_state_dict(state)

    def shutdown(self) -> None:
        """Close the group's envs and collector, then end the actor's process."""
        import ray

        self.group.close()
        ray.actor.exit_actor()


def connect_ray(ray_cfg):
    """Start a local Ray (``address: null``) or join a cluster; a clear error when it is
    not installed or the address does not answer. Returns the ``ray`` module."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("executor=ray: Ray is not installed; install the extra with "
                           "`pip install -e .[ray]`") from None
    if ray.is_initialized():
        return ray
    # Actor output (torchrl info lines, exit-time noise of multiprocessing) stays in Ray's
    # log files: what the driver needs comes back in the results and errors.
    kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if ray_cfg.address is None:
        # "local": a new Ray of this process, never a cluster another process runs here
        ray.init(address="local", num_cpus=ray_cfg.num_cpus or None, **kw)
    else:
        _probe(ray_cfg.address)  # Ray itself retries an unreachable head for minutes
        try:
            ray.init(address=ray_cfg.address, **kw)
        except Exception as err:  # ConnectionError, ValueError, ...
            raise ConnectionError(f"ray.address: no Ray cluster answers at "
                                  f"{ray_cfg.address!r} ({type(err).__name__}: "
                                  f"{str(err).splitlines()[0] if str(err) else ''})") from None
    return ray


def _probe(address: str, timeout: float = 5.0) -> None:
    """A TCP connection to a HOST:PORT head address, or a ConnectionError naming it."""
    import socket

    addr = address.removeprefix("ray://")
    host, sep, port = addr.rpartition(":")
    if address == "auto" or not sep or not port.isdigit():
        return  # "auto": Ray finds the local cluster's address itself, or says there is none
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as err:
        raise ConnectionError(f"ray.address: no Ray cluster answers at {address!r} "
                              f"({err.strerror or err})") from None


class RayExecutor:
    """One Ray actor per lane group; each outer step calls all of them at once.

    The actors build their groups from the run's config in their own processes (learners
    are never pickled across); only targets, J and :class:`InnerResult` travel. A stop
    request reaches the actors through a second call slot (threaded actors), so an inner
    phase ends after its current update. A dead actor raises :class:`GroupFailure`;
    :meth:`restore` replaces it (the trainer then re-runs the outer iteration).
    """

    name = "ray"

    def __init__(self, cfg, ray_module=None):
        self.ray = ray_module or connect_ray(cfg.ray)
        self.cfg = cfg
        self.config = cfg.to_dict()
        G = cfg.inner.lane_groups
        self.sizes = [cfg.trainer.lanes // G] * G
        self.num_lanes = sum(self.sizes)
        self._remote = self.ray.remote(_GroupActor).options(
            num_cpus=cfg.ray.cpus_per_actor, max_concurrency=2)
        self._stop = False
        self.actors = [self._spawn(g) for g in range(G)]
        self.placement = self._get([a.where.remote() for a in self.actors])

    def _spawn(self, index: int):
        return self._remote.remote(self.config, index, self.cfg.ray.threads_per_actor)

    @property
    def pids(self) -> list[int]:
        """The groups' process ids, in group order."""
        return [p["pid"] for p in self.placement]

    def _get(self, refs: list) -> list:
        """``ray.get`` that forwards a stop request to the actors while it waits, and turns
        a dead actor into :class:`GroupFailure`."""
        ray = self.ray
        forwarded = False
        pending = list(refs)
        try:
            while pending:
                _, pending = ray.wait(pending, num_returns=len(pending), timeout=0.2)
                if self._stop and not forwarded:
                    for a in self.actors:
                        a.request_stop.remote()
                    forwarded = True
            return ray.get(refs)
        except ray.exceptions.RayActorError as err:
            dead = []
            for i, r in enumerate(refs):
                try:
                    ray.get(r, timeout=0)
                except ray.exceptions.RayActorError:
                    dead.append(i)
                except Exception:
                    pass
            raise GroupFailure(dead or list(range(len(refs))), type(err).__name__) from None

    def reset(self, targets: Tensor, with_J: bool) -> tuple[Tensor, Tensor | None]:
        out = self._get([a.reset.remote(t, with_J) for a, t in
                         zip(self.actors, split_targets(targets, self.sizes), strict=True)])
        return torch.cat([t for t, _ in out]), (torch.cat([j for _, j in out]) if with_J else None)

    def step(self, targets: Tensor | None, frames: int) -> InnerResult:
        parts = [None] * len(self.actors) if targets is None else split_targets(targets, self.sizes)
        return InnerResult.merge(self._get([a.step.remote(t, frames) for a, t in
                                            zip(self.actors, parts, strict=True)]))

    def evaluate_at(self, points: Tensor, episodes: int) -> Tensor:
        e = reference_episodes(episodes, len(self.actors))
        return torch.stack(self._get([a.evaluate_at.remote(points, e) for a in self.actors])).mean(0)

    def evaluate_at_stats(self, points: Tensor, episodes: int) -> tuple[Tensor, Tensor]:
        e = reference_episodes(episodes, len(self.actors))
        return combine_stats(self._get([a.evaluate_at_stats.remote(points, e)
                                        for a in self.actors]))

    def request_stop(self) -> None:
        # Called from a signal handler: only a flag here; _get forwards it to the actors.
        self._stop = True

    def restart(self) -> None:
        self._get([a.restart.remote() for a in self.actors])

    def save(self, run_dir: str, tag: str) -> list[dict]:
        paths = [group_file(run_dir, g, tag) for g in range(len(self.actors))]
        shas = self._get([a.save.remote(os.path.abspath(p)) for a, p in
                          zip(self.actors, paths, strict=True)])
        return [{"file": os.path.relpath(p, run_dir), "sha256": s}
                for p, s in zip(paths, shas, strict=True)]

    def load(self, run_dir: str, entries: list[dict]) -> None:
        _check_entries(entries, len(self.actors))
        self._get([a.load.remote(os.path.abspath(os.path.join(run_dir, e["file"])), e["sha256"])
                   for a, e in zip(self.actors, entries, strict=True)])

    def load_states(self, states: list[dict]) -> None:
        self._get([a.load_state_dict.remote(s) for a, s in zip(self.actors, states, strict=True)])

    def restore(self, run_dir: str | None, entries: list[dict] | None) -> None:
        """After a :class:`GroupFailure`: every actor is rebuilt from the config (the dead
        ones and the ones that ran on), then loaded from ``entries`` (the last checkpoint's
        group files; None: the freshly built state is the run's start)."""
        for a in self.actors:
            with contextlib.suppress(Exception):
                self.ray.kill(a)
        self.actors = [self._spawn(g) for g in range(len(self.sizes))]
        self.placement = self._get([a.where.remote() for a in self.actors])
        if entries:
            self.load(run_dir, entries)

    def close(self) -> None:
        """End the actors: a clean shutdown first (envs closed), then a kill."""
        refs = []
        for a in self.actors:
            with contextlib.suppress(Exception):
                refs.append(a.shutdown.remote())
        with contextlib.suppress(Exception):
            self.ray.wait(refs, num_returns=len(refs), timeout=10)
        for a in self.actors:
            with contextlib.suppress(Exception):
                self.ray.kill(a)
        self.actors = []


def run_tasks(fn, jobs: list[dict], ray_cfg, *, cpus_per_task: float = 1.0, on_result=None,
              describe=None) -> list:
    """``fn(**job)`` for every job as concurrent Ray tasks of ``cpus_per_task`` CPUs (the
    seed grids of the experiment scripts, the runs of ``compare.py``), on the Ray of
    ``ray_cfg`` (``connect_ray``). Results come back in the order of ``jobs``;
    ``on_result(job, result)`` is called as each finishes. A failed task raises after the
    others have finished, naming the job (``describe(job)``: what to show of it)."""
    if not jobs:
        return []
    ray = connect_ray(ray_cfg)
    task = ray.remote(num_cpus=cpus_per_task, max_retries=0)(fn)
    refs = {task.remote(**job): i for i, job in enumerate(jobs)}
    results: list = [None] * len(jobs)
    errors = []
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        i = refs[ready[0]]
        try:
            results[i] = ray.get(ready[0])
        except Exception as err:  # noqa: BLE001 -- reported with its job below
            errors.append((jobs[i], err))
            continue
        if on_result is not None:
            on_result(jobs[i], results[i])
    if errors:
        job, err = errors[0]
        shown = describe(job) if describe else job
        raise RuntimeError(f"{len(errors)} of {len(jobs)} tasks failed; first: {shown}: {err}")
    return results


def make_executor(cfg):
    """The executor of ``cfg.executor`` with ``cfg.inner.lane_groups`` groups."""
    if cfg.executor == "ray":
        return RayExecutor(cfg)
    return SerialExecutor.from_config(cfg)



def read_group_states(run_dir: str, state: dict) -> list[dict]:
    """The lane groups' states that a trainer checkpoint ``state`` lists (files checked
    against their SHA-256), in group order."""
    out = []
    for e in state.get("groups") or []:
        path = os.path.join(run_dir, e["file"])
        if file_sha256(path) != e["sha256"]:
            raise CheckpointError(f"{path}: SHA-256 differs from the one the run's checkpoint lists")
        out.append(load_checkpoint(path))
    return out
