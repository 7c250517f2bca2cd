"""A lane group: one lower level (one inner learner, or stand-ins) serving ``lanes / G``
lanes, with its own random streams.

Each group owns its random streams (torch, NumPy, Python): a group's calls run under its
own RNG state, swapped in and out, so that a group computes the same numbers in this
process or in a Ray actor, and the driver's streams (the configurator's sampling) do not
depend on where the groups run. A group is built from a picklable build function
``build_lanes(index)`` (the factory's), never from the run config.
"""

from __future__ import annotations

import contextlib
import copy
import inspect
import os
import threading
import time

import torch
from torch import Tensor

from ..checkpoint import CheckpointError, file_sha256, load_checkpoint, save_checkpoint
from ..guards import NonFiniteError, nonfinite_entries
from ..seeding import rng_state, seed_everything, set_rng_state
from ..upper import INNER_RESETS, InnerResult


class GroupFailure(RuntimeError):
    """A group's process died during a call (``groups`` lists their indices)."""

    def __init__(self, groups: list[int], cause: str):
        self.groups = groups
        super().__init__(f"lane group(s) {groups} failed: {cause}")


class LaneGroup:
    """One lower level serving ``num_lanes`` lanes, with its own random streams.

    Args:
        lanes: the group's lower level (kept as ``lower``), a
            :class:`~bilevel_torchrl.lower.GroupLanes` (``configure``, ``train``, ``evaluate``,
            ``evaluate_at``; ``state_dict`` when it has state).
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
        self.lower, self.index = lanes, index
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
    def build(cls, build_lanes, index: int, seed: int, inner_reset: str = "none") -> LaneGroup:
        """Group ``index``, its lanes built by ``build_lanes(index)`` in this process under
        the streams of ``seed``, whatever the process (so serial and Ray agree); the
        process's own streams are left as they were."""
        outer = rng_state()
        try:
            seed_everything(seed)
            lanes = build_lanes(index)
            return cls(lanes, index, rng_state(), inner_reset=inner_reset)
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
            self.targets = _as_targets(self.lower.configure(targets), self.num_lanes, targets.shape[-1])
            J = _as_J(self.lower.evaluate(), self.num_lanes) if with_J else None
        return self.targets.clone(), J

    def step(self, targets: Tensor | None, frames: int) -> InnerResult:
        """Configure ``targets`` (None: go on with the current ones, finishing a phase a
        stop request cut short), train ``frames`` inner frames per lane, evaluate J."""
        t0 = time.perf_counter()
        with self._own_rng():
            if targets is not None:
                self.targets = _as_targets(self.lower.configure(targets), self.num_lanes, targets.shape[-1])
            info = self._train(frames)
            t1 = time.perf_counter()
            info = dict(info or {})
            ran = int(info.pop("lane_frames", frames))
            warnings = int(info.pop("mujoco_warnings", 0))
            metrics = {k: float(val) for k, val in info.items()
                       if isinstance(val, int | float) and not isinstance(val, bool)}
            stopped = ran < frames
            J, se, scores = (None, None, {}) if stopped else self._evaluate_scored()
        timings = {"phase_s": t1 - t0, "evaluate_s": time.perf_counter() - t1}
        return InnerResult(self.targets.clone(), J, ran, stopped, warnings, metrics, timings,
                           J_stderr=se, scores=scores)

    def warm_up(self, targets: Tensor, frames: int) -> int:
        """Train ``frames`` inner frames per lane at each of ``targets`` ``[chunks, l, d]`` in
        turn, without evaluating J (the learner's warm-up before the first outer iteration);
        with ``inner_reset="per_episode"`` the warmed-up learner becomes the initial state.
        Returns the frames per lane it ran (fewer after a stop request)."""
        ran = 0
        with self._own_rng():
            for chunk in targets:
                if self._stop.is_set():
                    break
                self.targets = _as_targets(self.lower.configure(chunk), self.num_lanes,
                                           chunk.shape[-1])
                info = self._train(frames)
                ran += int(dict(info or {}).get("lane_frames", frames))
            if self.initial is not None:
                self.initial = copy.deepcopy(_learner_state(self.lower))
        return ran

    def _train(self, frames: int):
        """An inner phase of ``frames``, stoppable where the lanes' ``train`` takes a
        ``should_stop``."""
        if self._stoppable:
            return self.lower.train(frames, should_stop=self._stop.is_set)
        return self.lower.train(frames)

    def _evaluate_scored(self) -> tuple[Tensor, Tensor, dict]:
        """J, its standard error and the teachers' scores (``InnerResult.scores``) at the
        realized targets, from one set of episodes where the lanes report scores."""
        if not hasattr(self.lower, "evaluate_scores"):
            return (*self._evaluate(), {})
        out = dict(self.lower.evaluate_scores())
        J, se = _as_J(out.pop("J"), self.num_lanes), _as_J(out.pop("J_stderr"), self.num_lanes)
        return J, se, {k: _as_J(val, self.num_lanes) for k, val in out.items()}

    def evaluate_at_scores(self, points: Tensor, episodes: int | None = None) -> dict[str, Tensor]:
        """J, ``J_stderr`` and the teachers' scores at ``points`` ``[n, d]`` (no training):
        the lanes' ``scores_at``, or J and its standard error alone."""
        if not hasattr(self.lower, "scores_at"):
            J, se = self.evaluate_at_stats(points, episodes)
            return {"J": J, "J_stderr": se}
        with self._own_rng():
            out = self.lower.scores_at(points, episodes)
        return {k: torch.as_tensor(val, dtype=torch.float32).reshape(-1) for k, val in out.items()}

    def _evaluate(self) -> tuple[Tensor, Tensor]:
        """J at the realized targets and its standard error (0 where the lanes have no
        ``evaluate_stats``: a closed-form J)."""
        if hasattr(self.lower, "evaluate_stats"):
            J, se = self.lower.evaluate_stats()
            return _as_J(J, self.num_lanes), _as_J(se, self.num_lanes)
        return _as_J(self.lower.evaluate(), self.num_lanes), torch.zeros(self.num_lanes)

    def restart(self) -> None:
        """Reload the learner's initial state (``inner_reset="per_episode"``; otherwise a
        no-op), as the next :meth:`reset` would; the random streams are not rewound."""
        if self.initial is not None:
            with self._own_rng():
                self._restart()

    def _restart(self) -> None:
        self._load(self.initial)

    def evaluate_at(self, points: Tensor, episodes: int | None = None) -> Tensor:
        """J of this group's learner at ``points`` ``[n, 2]`` (no training)."""
        return self.evaluate_at_stats(points, episodes)[0]

    def evaluate_at_stats(self, points: Tensor, episodes: int | None = None
                          ) -> tuple[Tensor, Tensor]:
        """J of this group's learner at ``points`` ``[n, 2]`` and its standard error over the
        episodes (0 for lanes without ``evaluate_at_stats``: a closed-form J)."""
        with self._own_rng():
            kw = {"episodes": episodes} if self._episodes_kw and episodes is not None else {}
            if hasattr(self.lower, "evaluate_at_stats"):
                J, se = self.lower.evaluate_at_stats(points, **kw)
            else:
                J = self.lower.evaluate_at(points, **kw)
                se = torch.zeros(len(points))
        return (torch.as_tensor(J, dtype=torch.float32).reshape(-1),
                torch.as_tensor(se, dtype=torch.float32).reshape(-1))

    def evaluate_after_phase_stats(self, points: Tensor, frames: int,
                                   episodes: int | None = None) -> tuple[Tensor, Tensor]:
        """J at ``points`` ``[n, d]`` after the inner phase an outer step would run there:
        from the learner every outer episode starts from (``inner_reset="per_episode"``; else
        the learner as it is now), its lanes configured at up to ``num_lanes`` points at a
        time, ``frames`` inner frames trained, then J evaluated at each lane's point. The
        learner is put back afterwards; the random streams go on. After a stop request the
        points not yet done get NaN (the trainer drops such a reference)."""
        l = self.num_lanes
        J, se = [], []
        with self._own_rng():
            now = copy.deepcopy(_learner_state(self.lower))
            start = self.initial if self.initial is not None else now
            targets = self.targets
            try:
                for i in range(0, len(points), l):
                    chunk = points[i:i + l]
                    if not self._stop.is_set():
                        pad = torch.cat([chunk, chunk[-1:].expand(l - len(chunk), -1)])
                        self._load(start)
                        self.lower.configure(pad)
                        self._train(frames)
                    if self._stop.is_set():  # skipped, or its phase cut short: no J
                        J.append(torch.full((len(chunk),), float("nan")))
                        se.append(torch.full((len(chunk),), float("nan")))
                        continue
                    j, s = self._evaluate_episodes(episodes)
                    J.append(j[:len(chunk)])
                    se.append(s[:len(chunk)])
            finally:
                self._load(now)
                if targets is not None:
                    self.targets = _as_targets(self.lower.configure(targets), l,
                                               targets.shape[-1])
        return torch.cat(J).float(), torch.cat(se).float()

    def _load(self, state: dict) -> None:
        outer = rng_state()  # the learner's load sets the streams it saved: undo that
        try:
            _load_learner_state(self.lower, copy.deepcopy(state))
        finally:
            set_rng_state(outer)

    def _evaluate_episodes(self, episodes: int | None) -> tuple[Tensor, Tensor]:
        """J of every lane at its own configuration, on ``episodes`` episodes each (None: the
        lanes' own number)."""
        if episodes is not None and hasattr(self.lower, "eval_episodes"):
            saved, self.lower.eval_episodes = self.lower.eval_episodes, episodes
            try:
                return self._evaluate()
            finally:
                self.lower.eval_episodes = saved
        return self._evaluate()

    def request_stop(self) -> None:
        self._stop.set()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        lanes = self.lower.state_dict() if hasattr(self.lower, "state_dict") else {}
        return {"kind": "bilevel_torchrl.LaneGroup", "index": self.index,
                "num_lanes": self.num_lanes, "lanes": lanes, "rng": self._rng,
                "targets": self.targets, "initial": self.initial}

    def load_state_dict(self, state: dict) -> None:
        if int(state.get("num_lanes", self.num_lanes)) != self.num_lanes:
            raise CheckpointError(f"lane group {self.index}: the checkpoint's group serves "
                                  f"{state['num_lanes']} lanes, this one {self.num_lanes}")
        if state.get("lanes") and hasattr(self.lower, "load_state_dict"):
            with self._own_rng():  # a learner's load may set the global streams
                self.lower.load_state_dict(state["lanes"])
        self._rng = state["rng"]
        self.targets = state.get("targets")
        if self.initial is not None and state.get("initial") is not None:
            self.initial = state["initial"]  # the run's own start (inner_init may have moved)

    def save(self, path: str) -> str:
        """Write this group's state atomically to ``path``; returns the file's SHA-256. A
        learner whose state holds NaN or inf is never saved (:class:`NonFiniteError`)."""
        state = self.state_dict()
        # a replay buffer's storage is allocated whole and uninitialized beyond what it holds;
        # what it holds passed the env's own guard (envs.batch) as it was collected
        bad = nonfinite_entries(state, skip=("buffer",))
        if bad:
            raise NonFiniteError(f"{os.path.basename(path)}: the lower level's "
                                 f"{', '.join(bad[:4])} hold NaN or inf, so they are not saved")
        save_checkpoint(state, path)
        return file_sha256(path)

    def load(self, path: str, sha256: str | None = None) -> None:
        """Load a file written by :meth:`save`, after checking its SHA-256 when given."""
        if sha256 is not None and file_sha256(path) != sha256:
            raise CheckpointError(f"{path}: SHA-256 differs from the one the run's checkpoint "
                                  f"lists; the group's file was changed or replaced")
        self.load_state_dict(load_checkpoint(path))

    def close(self) -> None:
        close = getattr(self.lower, "close", None)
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


def _as_targets(t, n: int, d: int) -> Tensor:
    """The realized configurations ``[n, d]`` a lower level returned, checked."""
    t = torch.as_tensor(t, dtype=torch.float32)
    if t.numel() != n * d or not bool(torch.isfinite(t).all()):
        raise ValueError(f"lanes.configure: must return {n} finite configurations [{n}, {d}], "
                         f"got {t.tolist()}")
    return t.reshape(n, d)


def _as_J(J, n: int) -> Tensor:
    return torch.as_tensor(J, dtype=torch.float32).reshape(n)
