"""One outer episode per lane: the configurator's (or a teacher's) K outer steps on the
lower level, as a TensorDict ``[lanes, K]`` of outer transitions; and how a stop request
cuts it short so that a resume can finish it.

A configurator proposes shifts (``act``); a teacher (``outer.teachers``: ``places``)
proposes configurations: its evaluation-only proposals run on the lanes with no inner phase
(``UpperMDP.probe``), then its training proposal is the step (``UpperMDP.place``), and it
observes the lower level's scores after each.
"""

from __future__ import annotations

import time

import torch
from tensordict import TensorDict

from ..upper import UpperState

#: Probes of one outer step before a teacher that never proposes a training step is stopped
#: (robust PLR and ACCEL at a tiny ``teacher.replay_prob``).
MAX_PROBES = 1000


class Interrupted(Exception):
    """A stop request cut an outer iteration short (its state is in ``trainer.partial``)."""


def collect(trainer, deterministic: bool = False) -> TensorDict:
    """One outer episode per lane of ``trainer`` (a ``NestedTrainer``), ``[lanes, K]``.

    ``deterministic`` asks the configurator for its mean shift (evaluation). A stop
    request (SIGINT/SIGTERM) ends the current inner phase early, after its current
    update; the episode so far is kept in ``trainer.partial`` and :class:`Interrupted` is
    raised, so that ``run`` can checkpoint it and a resume can finish it.
    """
    mdp, L, K = trainer.mdp, trainer.cfg.lanes, trainer.upper.horizon
    teacher = getattr(trainer.configurator, "places", False)
    if teacher and deterministic:
        raise ValueError(f"deterministic: a teacher ({type(trainer.configurator).__name__}) has "
                         f"no mean policy to evaluate; judge its learner with "
                         f"scripts/robustness.py")
    p, trainer.partial = trainer.partial, None
    if p is None:
        p = {"k": 0, "steps": [], "state": mdp.reset(trainer.inner_frames // L).to_dict(),
             "pending": None, "frames_done": 0}
    steps, s = list(p["steps"]), UpperState.from_dict(p["state"])
    for k in range(p["k"], K):
        where = f"outer iteration {trainer.iteration + 1}, outer step {k}"
        t0 = time.perf_counter()
        if p["pending"] is None or k > p["k"]:
            td = TensorDict({"observation": mdp.observation(s), "target": s.targets.clone(),
                             "step": torch.full((L,), k, dtype=torch.long)}, batch_size=[L])
            if teacher:
                out, res, shift = teacher_step(trainer, s, td, where)
            else:
                td = trainer.configurator.act(td, deterministic)            # propose shifts
                out, res, shift = mdp.step(s, td["action"], where)          # lower level
            td["shift"] = shift
            done_before = 0
        else:  # resuming an inner phase that a stop request cut short
            td, done_before = p["pending"], p["frames_done"]
            out, res = mdp.finish(s, td["shift"], trainer.upper.phase_frames - done_before, where)
        trainer.timings["inner"] += time.perf_counter() - t0
        trainer.inner_frames += res.frames * L
        if out is None:  # stopped inside the phase
            trainer.partial = {"k": k, "steps": steps, "state": s.to_dict(), "pending": td,
                               "frames_done": done_before + res.frames}
            raise Interrupted
        if teacher:  # the scores after the phase the learner trained
            trainer.configurator.observe(res.scores)
        R = out.reward
        se = res.J_stderr if res.J_stderr is not None else torch.full((L,), float("nan"))
        td["next"] = TensorDict({
            "observation": mdp.observation(out.state),
            "reward": (R * trainer.cfg.reward_scale).reshape(L, 1),
            "raw_reward": R.reshape(L, 1),
            "J": out.state.J.reshape(L, 1),
            # the lane's best evaluation episode (PAIRED's regret); J where none is reported
            "J_max": res.scores.get("J_max", out.state.J).float().reshape(L, 1),
            "J_stderr": se.float().reshape(L, 1),
            "cost": out.cost.reshape(L, 1),
            "shift": out.shift,
            "target": out.state.targets.clone(),
            "done": torch.full((L, 1), out.done),
            "terminated": torch.full((L, 1), out.done),  # K steps is the whole upper MDP
            "truncated": torch.zeros(L, 1, dtype=torch.bool),
        }, batch_size=[L])
        steps.append(td)
        s = out.state
        trainer.outer_steps += 1
        trainer._fire("on_outer_step", k, res, out)
        if trainer._stop and k < K - 1:  # stop between two outer steps
            trainer.partial = {"k": k + 1, "steps": steps, "state": s.to_dict(),
                               "pending": None, "frames_done": 0}
            raise Interrupted
    return torch.stack(steps, dim=1)


def teacher_step(trainer, s: UpperState, td: TensorDict, where: str):
    """A teacher's outer step: its evaluation-only proposals (robust PLR's new
    configurations, ACCEL's edits), each probed on the lanes with no learner update and
    observed, then its training proposal placed: ``(UpperStep | None, InnerResult, shift)``
    as ``UpperMDP.step``. ``td`` gets the ``action``: the change to the placed configuration."""
    mdp, teacher = trainer.mdp, trainer.configurator
    for _ in range(MAX_PROBES + 1):
        configs, train = teacher.propose(td)
        if train:
            break
        res = mdp.probe(configs)
        teacher.observe(res.scores)
    else:
        raise RuntimeError(f"{where}: the teacher probed {MAX_PROBES} times without a training "
                           f"step; raise teacher.replay_prob (now "
                           f"{getattr(teacher.cfg, 'replay_prob', '?')})")
    out, res, shift = mdp.place(s, configs, where)
    td["action"] = shift.float()
    return out, res, shift
