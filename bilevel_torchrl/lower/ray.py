"""The Ray executor: one Ray actor per lane group, all groups of an outer step at once, on a
local Ray or a cluster; and a runner of concurrent Ray tasks for the experiment scripts."""

from __future__ import annotations

import contextlib
import os

import torch
from torch import Tensor

from ..upper import InnerResult
from .group import GroupFailure, LaneGroup
from .serial import (
    check_groups,
    combine_scores,
    combine_stats,
    group_file,
    group_paths,
    reference_episodes,
    split_targets,
)


class _GroupActor:
    """A lane group inside a Ray actor, built there by the build function it was sent."""

    def __init__(self, build_lanes, index: int, seed: int, inner_reset: str, threads: int):
        if threads:
            torch.set_num_threads(threads)
        self.group = LaneGroup.build(build_lanes, index, seed, inner_reset)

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

    def warm_up(self, targets, frames):
        return self.group.warm_up(targets, frames)

    def evaluate_after_phase_stats(self, points, frames, episodes):
        return self.group.evaluate_after_phase_stats(points, frames, episodes)

    def evaluate_at_stats(self, points, episodes):
        return self.group.evaluate_at_stats(points, episodes)

    def evaluate_at_scores(self, points, episodes):
        return self.group.evaluate_at_scores(points, episodes)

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

    The actors build their groups in their own processes with ``build_lanes(index)`` (a
    picklable function: the factory's, over the run's config), so learners are never
    pickled across; only configurations, J and :class:`~bilevel_torchrl.upper.InnerResult`
    travel. A stop request reaches the actors through a second call slot (threaded
    actors), so an inner phase ends after its current update. A dead actor raises
    :class:`GroupFailure`; :meth:`restore` replaces it (the trainer then re-runs the outer
    iteration).

    Args:
        build_lanes: ``build_lanes(index)`` -> the lanes of group ``index``.
        seeds: each group's seed (their number is G).
        lanes_per_group: lanes each group serves.
        ray_cfg: a ``lower.RayConfig`` (address, CPUs, threads per actor).
        inner_reset: ``upper.inner_reset`` of the groups.
        ray_module: an initialized ``ray`` (default: :func:`connect_ray` of ``ray_cfg``).
    """

    name = "ray"

    def __init__(self, build_lanes, seeds: list[int], lanes_per_group: int, ray_cfg,
                 inner_reset: str = "none", ray_module=None):
        self.ray = ray_module or connect_ray(ray_cfg)
        self.build_lanes, self.seeds = build_lanes, list(seeds)
        self.inner_reset, self.threads = inner_reset, int(ray_cfg.threads_per_actor)
        self.sizes = [int(lanes_per_group)] * len(self.seeds)
        self.num_lanes = sum(self.sizes)
        self._remote = self.ray.remote(_GroupActor).options(
            num_cpus=ray_cfg.cpus_per_actor, max_concurrency=2)
        self._stop = False
        self.actors = [self._spawn(g) for g in range(len(self.seeds))]
        self.placement = self._get([a.where.remote() for a in self.actors])

    def _spawn(self, index: int):
        return self._remote.remote(self.build_lanes, index, self.seeds[index], self.inner_reset,
                                   self.threads)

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

    def warm_up(self, targets: Tensor, frames: int) -> int:
        parts = torch.split(targets, self.sizes, dim=1)
        return min(self._get([a.warm_up.remote(t, frames) for a, t in
                              zip(self.actors, parts, strict=True)]))

    def evaluate_at(self, points: Tensor, episodes: int) -> Tensor:
        e = reference_episodes(episodes, len(self.actors))
        return torch.stack(self._get([a.evaluate_at.remote(points, e) for a in self.actors])).mean(0)

    def evaluate_at_stats(self, points: Tensor, episodes: int) -> tuple[Tensor, Tensor]:
        e = reference_episodes(episodes, len(self.actors))
        return combine_stats(self._get([a.evaluate_at_stats.remote(points, e)
                                        for a in self.actors]))

    def evaluate_at_scores(self, points: Tensor, episodes: int,
                           groups: list[int] | None = None) -> dict[str, Tensor]:
        chosen = [self.actors[i] for i in check_groups(groups, len(self.actors))]
        e = reference_episodes(episodes, len(chosen))
        return combine_scores(self._get([a.evaluate_at_scores.remote(points, e)
                                         for a in chosen]))

    def evaluate_after_phase_stats(self, points: Tensor, frames: int, episodes: int
                                   ) -> tuple[Tensor, Tensor]:
        e = reference_episodes(episodes, len(self.actors))
        return combine_stats(self._get([a.evaluate_after_phase_stats.remote(points, frames, e)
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
        paths = group_paths(run_dir, entries, len(self.actors))
        self._get([a.load.remote(path, sha) for a, (path, sha) in
                   zip(self.actors, paths, strict=True)])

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
