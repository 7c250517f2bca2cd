"""The serial executor (the lane groups in this process, one after another) and what both
executors share: splitting lanes over groups, combining the groups' J, the groups' files."""

from __future__ import annotations

import math
import os

import torch
from torch import Tensor

from ..checkpoint import CheckpointError, file_sha256, inside, load_checkpoint
from ..upper import InnerResult
from .group import LaneGroup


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


def combine_scores(parts: list[dict]) -> dict[str, Tensor]:
    """The groups' :meth:`LaneGroup.evaluate_at_scores`: J and its standard error as
    :func:`combine_stats`, ``return_max`` and ``J_max`` the highest, the other scores the mean over the
    groups (the keys all groups report)."""
    J, se = combine_stats([(p["J"], p["J_stderr"]) for p in parts])
    out = {"J": J, "J_stderr": se}
    for k in sorted(set(parts[0]).intersection(*parts[1:]) - {"J", "J_stderr"}):
        vals = torch.stack([p[k] for p in parts])
        out[k] = vals.amax(0) if k in ("return_max", "J_max") else vals.mean(0)
    return out


def check_groups(groups: list[int] | None, count: int) -> list[int]:
    """The lane groups ``groups`` names (None: all ``count``), each checked."""
    if groups is None:
        return list(range(count))
    bad = [g for g in groups if not 0 <= int(g) < count]
    if not groups or bad:
        raise ValueError(f"groups: must name lane groups in [0, {count}), got {list(groups)}")
    return [int(g) for g in groups]


def group_file(run_dir: str, index: int, tag: str) -> str:
    return os.path.join(run_dir, "groups", f"group{index:03d}_{tag}.pt")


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
    def build(cls, build_lanes, seeds: list[int], inner_reset: str = "none") -> SerialExecutor:
        """``len(seeds)`` groups, group g built by ``build_lanes(g)`` under ``seeds[g]``."""
        return cls([LaneGroup.build(build_lanes, g, s, inner_reset) for g, s in enumerate(seeds)])

    def reset(self, targets: Tensor, with_J: bool) -> tuple[Tensor, Tensor | None]:
        out = [g.reset(t, with_J) for g, t in zip(self.groups, split_targets(targets, self.sizes),
                                                   strict=True)]
        J = torch.cat([j for _, j in out]) if with_J else None
        return torch.cat([t for t, _ in out]), J

    def step(self, targets: Tensor | None, frames: int) -> InnerResult:
        parts = [None] * len(self.groups) if targets is None else split_targets(targets, self.sizes)
        return InnerResult.merge([g.step(t, frames) for g, t in zip(self.groups, parts,
                                                                     strict=True)])

    def warm_up(self, targets: Tensor, frames: int) -> int:
        """Each group's :meth:`LaneGroup.warm_up` on its lanes' share of ``targets``
        ``[chunks, lanes, d]``; the frames per lane the slowest ran."""
        parts = torch.split(targets, self.sizes, dim=1)
        return min(g.warm_up(t, frames) for g, t in zip(self.groups, parts, strict=True))

    def evaluate_at(self, points: Tensor, episodes: int) -> Tensor:
        """J at ``points`` from every group's learner, each on its share of the episodes;
        the mean over the groups (one group: its learner's J)."""
        return self.evaluate_at_stats(points, episodes)[0]

    def evaluate_at_stats(self, points: Tensor, episodes: int) -> tuple[Tensor, Tensor]:
        """:meth:`evaluate_at` and the standard error of that mean (:func:`combine_stats`)."""
        e = reference_episodes(episodes, len(self.groups))
        return combine_stats([g.evaluate_at_stats(points, e) for g in self.groups])

    def evaluate_at_scores(self, points: Tensor, episodes: int,
                           groups: list[int] | None = None) -> dict[str, Tensor]:
        """J, its standard error and the scores at ``points`` (:func:`combine_scores`) from
        the learners of ``groups`` (default: all; PAIRED's protagonist is group 0)."""
        chosen = [self.groups[i] for i in check_groups(groups, len(self.groups))]
        e = reference_episodes(episodes, len(chosen))
        return combine_scores([g.evaluate_at_scores(points, e) for g in chosen])

    def evaluate_after_phase_stats(self, points: Tensor, frames: int, episodes: int
                                   ) -> tuple[Tensor, Tensor]:
        """J at ``points`` after an inner phase of ``frames`` from each group's episode-start
        learner (:meth:`LaneGroup.evaluate_after_phase_stats`), combined as
        :meth:`evaluate_at_stats` combines the groups."""
        e = reference_episodes(episodes, len(self.groups))
        return combine_stats([g.evaluate_after_phase_stats(points, frames, e)
                              for g in self.groups])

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
        for g, (path, sha) in zip(self.groups, group_paths(run_dir, entries, len(self.groups)),
                                  strict=True):
            g.load(path, sha)

    def load_states(self, states: list[dict]) -> None:
        for g, s in zip(self.groups, states, strict=True):
            g.load_state_dict(s)

    def close(self) -> None:
        for g in self.groups:
            g.close()


def group_paths(run_dir: str, entries, groups: int | None = None) -> list[tuple[str, str]]:
    """``(path, sha256)`` of each lane-group file a checkpoint lists, each path kept inside
    the run folder (``checkpoint.inside``: a path read from a file is data); ``groups``: the
    number this run has."""
    if not isinstance(entries, list) or not all(
            isinstance(e, dict) and isinstance(e.get("sha256"), str) for e in entries):
        raise CheckpointError(f"{run_dir}: the checkpoint's list of lane-group files is "
                              f"malformed")
    if groups is not None and len(entries) != groups:
        raise CheckpointError(f"the checkpoint holds {len(entries)} lane group file(s), this run "
                              f"has inner.lane_groups={groups}")
    return [(inside(run_dir, e.get("file"), "lane-group file"), e["sha256"]) for e in entries]


def read_group_states(run_dir: str, state: dict) -> list[dict]:
    """The lane groups' states that a trainer checkpoint ``state`` lists (files checked
    against their SHA-256), in group order."""
    out = []
    for path, sha in group_paths(run_dir, state.get("groups") or []):
        if file_sha256(path) != sha:
            raise CheckpointError(f"{path}: SHA-256 differs from the one the run's checkpoint lists")
        out.append(load_checkpoint(path))
    return out
