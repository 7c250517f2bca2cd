"""The final evaluation of a run: the trained configurator's mean policy on the final learner.

The S of a training iteration compares a *stochastic* outer episode (PPO explores) with the
oracle; the final evaluation compares the policy itself: the grid reference on the final
inner learner(s) (W*, W*_fresh, W_fixed, and the grid oracle's own plan), then one
deterministic outer episode per lane. Its inner phases train the learner as any episode's
do; nothing of it is checkpointed, so a resume goes on from the last iteration's state.

``normalized_score`` compares that episode's R with W*, which the grid reference measures
another way: on the frozen learner (no inner phases along the path), and as the maximum over
noisy J, so that even the oracle's own plan, run as an episode, scores below 1 on average.
``normalized_score_paired`` compares like with like: the grid oracle's plan and staying put
are run as deterministic episodes too, each from the same learner state and random streams
as the configurator's, and S = (R - R_fixed) / (R_oracle - R_fixed).
"""

from __future__ import annotations

import os
import shutil
import tempfile

from ..outer import FixedConfigurator, normalized_score, undefined_score_reason


def final_evaluation(trainer) -> dict:
    """Scalars of the final evaluation of a :class:`~.loop.NestedTrainer` (see the module):
    ``upper_return`` (R of the deterministic episode, discounted, mean over lanes), its
    ``normalized_score`` against W* and ``normalized_score_fresh`` against W*_fresh, the
    shift distance, J and cost of the episode, where it ends, and the oracle's plan."""
    up = trainer.upper
    # The run has ended: its callbacks (progress bars, dashboard, signal handlers) are closed,
    # and nothing of this evaluation belongs in its logs or checkpoints.
    callbacks, trainer.callbacks = trainer.callbacks, []
    try:
        return _evaluate(trainer, up)
    finally:
        trainer.callbacks = callbacks


def _evaluate(trainer, up) -> dict:
    ref = trainer.reference()
    out = {}
    if trainer.oracle_kind == "grid":
        g = trainer.oracle
        starts = g.reset_indices(up.reset_mode, up.start_config)
        plan = g.paths(starts)  # [starts, K + 1]
        plan_shift = sum(g.shifts[g.policies[k, plan[:, k]]].norm(dim=-1)
                         for k in range(up.horizon))
        out["oracle_plan_shift_distance"] = float(plan_shift.mean())
        out.update({f"oracle_plan_{n}_final": float(x) for n, x in
                    zip(_names(trainer), g.points[plan[:, -1]].mean(0), strict=True)})
    paired = trainer.oracle_kind == "grid" and trainer.configurator is not trainer.oracle
    snap = _Snapshot(trainer) if paired else None
    try:
        batch = trainer.collect(deterministic=True)
        R = float(trainer.discounted_return(batch, up.upper_discount).mean())
        if paired:
            R_or = snap.episode(trainer.oracle)
            R_fx = snap.episode(FixedConfigurator())
            out.update({"oracle_episode_return": R_or, "fixed_episode_return": R_fx,
                        "normalized_score_paired": normalized_score(R, R_fx, R_or)})
    finally:
        if snap is not None:
            snap.close()
    out.update({
        "upper_return": R,
        "shift_distance": float(batch["next", "shift"].norm(dim=-1).sum(1).mean()),
        "J_final": float(batch["next", "J"][:, -1].mean()),
        "J_mean": float(batch["next", "J"].mean()),
        "cost": float(batch["next", "cost"].sum(1).mean()),
        "J_stderr": float(batch["next", "J_stderr"].nanmean()),
        "W_star_bias": ref["oracle_W_star"] - ref["oracle_W_star_fresh"],
        "normalized_score": normalized_score(R, ref["oracle_W_fixed"], ref["oracle_W_star"]),
        "normalized_score_fresh": normalized_score(R, ref["oracle_W_fixed"],
                                                   ref["oracle_W_star_fresh"]),
    })
    why = undefined_score_reason(ref["oracle_W_fixed"], ref["oracle_W_star"])
    if why:
        out["normalized_score_undefined"] = why
    out.update(final_configuration(trainer.box, batch))
    out.update({k: ref[k] for k in ("oracle_W_star", "oracle_W_star_fresh", "oracle_W_fixed",
                                     "J_grid_neighbour_diff", "J_grid_stderr") if k in ref})
    return out


def final_configuration(box, batch) -> dict:
    """The mean final configuration over the lanes of an outer-episode ``batch``:
    ``target_x_final``, ``target_y_final`` on Reacher's box, ``config_final/<name>`` on any
    other."""
    end = batch["next", "target"][:, -1].mean(0)
    if box.names == ("x", "y"):
        return {"target_x_final": float(end[0]), "target_y_final": float(end[1])}
    return {f"config_final/{n}": float(x) for n, x in zip(box.names, end, strict=True)}


def _names(trainer) -> tuple[str, ...]:
    """The configuration's dimension names (x, y on Reacher's box)."""
    return tuple(trainer.box.names)


class _Snapshot:
    """The lane groups' state (learners and random streams) before the configurator's
    deterministic episode, so that the oracle's and the fixed episode start from it too. Kept
    in a folder of its own outside the run folder, removed after."""

    def __init__(self, trainer):
        self.trainer = trainer
        self.dir = tempfile.mkdtemp(prefix="final_evaluation_")
        os.makedirs(os.path.join(self.dir, "groups"), exist_ok=True)
        self.entries = trainer.executor.save(self.dir, "final")

    def episode(self, configurator) -> float:
        """R of one deterministic episode of ``configurator`` from the saved state."""
        tr = self.trainer
        tr.executor.load(self.dir, self.entries)
        keep, tr.configurator = tr.configurator, configurator
        try:
            batch = tr.collect(deterministic=True)
        finally:
            tr.configurator = keep
        return float(tr.discounted_return(batch, tr.upper.upper_discount).mean())

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)
