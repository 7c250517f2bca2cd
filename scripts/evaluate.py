"""Evaluate a bi-level checkpoint: J on a grid of targets, the configurator's path, the worst case.

    python scripts/evaluate.py runs/bilevel                   # newest good checkpoint of a run
    python scripts/evaluate.py runs/bilevel/checkpoints/ckpt_00000012.pt --json
    python scripts/evaluate.py runs/bilevel --phase-frames 250  # let the agent train along the path

Reports J (deterministic inner evaluation) at every point of the trainer's grid
over the target box, the configurator's deterministic path from each lane's reset
configuration (targets, J, upper rewards), the worst-case J over the grid (the
robustness figure: what an adversarial configurator could do), the grid oracle's W*
and W_fixed, W* re-evaluated on fresh episodes (W*_fresh, free of the maximum over
evaluation noise) and the path's normalized score against both. Writes a PNG of the path over the J
heatmap next to the checkpoint unless --no-plot. With --phase-frames 0 (default)
the agent does not train during the path.

The grid is the trainer's own (``trainer.oracle_grid`` of the run; 0: spacing =
``upper.max_shift``), so that W* is the figure the run logged. ``--grid N`` asks
for another; when its spacing is so coarse that every shift of at most
``upper.max_shift`` snaps back to its own grid point, the grid oracle cannot move
(W* is then W_fixed), and the report says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

import torch

from bilevel_torchrl._validate import MAX_EPISODES, MAX_GRID_AXIS
from bilevel_torchrl.api import read_run
from bilevel_torchrl.checkpoint import CheckpointError
from bilevel_torchrl.config import ConfigError
from bilevel_torchrl.console import count, path_arg, quiet_libraries
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.outer import normalized_score
from bilevel_torchrl.plotting import save_figure
from bilevel_torchrl.records import json_safe
from bilevel_torchrl.trainer.config import TEACHER_KINDS


def evaluate(path: str, grid: int | None = None, phase_frames: int = 0, plot: bool = True,
             episodes: int | None = None, executor: str = "serial",
             ray_address: str | None = None, device: str = "auto",
             plugin_modules: tuple[str, ...] = ()) -> dict:
    """``grid`` None: the run's own grid (the trainer's ``oracle_grid_size``); ``episodes``
    None: the run's ``trainer.reference_episodes`` per grid point."""
    def edit(raw):  # this script's grid, episodes and N along the path
        if grid is not None:
            raw["trainer"]["oracle_grid"] = grid
        if episodes is not None:
            raw["trainer"]["reference_episodes"] = episodes
        # N along the path (a checkpoint of an older version may name it inner_frames)
        raw["upper"] = {**{k: v for k, v in raw["upper"].items() if k != "inner_frames"},
                        "phase_frames": phase_frames}

    # The one reader of a run: where the groups run, the device and every path are the
    # command line's, never the file's, and nothing it names is imported (docs/security.md).
    point, cfg = read_run(path, plugin_modules, executor, ray_address, device, edit)
    state, used, run_dir = point.state, point.path, point.run_dir
    if cfg.trainer.configurator in TEACHER_KINDS:
        raise ValueError(f"{path}: a teacher's run (trainer.configurator="
                         f"{cfg.trainer.configurator}) has no configurator path; evaluate its "
                         f"learner with scripts/robustness.py {path} --out DIR")
    if cfg.trainer.configurator == "paired":  # the grid's J would average both learners
        raise ValueError(f"{path}: a PAIRED run has two learners; evaluate its protagonist "
                         f"(or --learner antagonist) with scripts/robustness.py {path} --out DIR")
    trainer = make_trainer(dataclasses.replace(cfg, run_dir=run_dir), write=False)
    # The grid is re-evaluated below, so its J (and the grid oracle configurator's, which
    # is the same grid) is not loaded: with --grid it may have another size.
    own = trainer.configurator is trainer.oracle
    trainer.load_state_dict(dict(state, grid_J=None,
                                 configurator={} if own else state["configurator"]), run_dir)
    # The trainer's own reference: J on the grid (trainer.reference_episodes each), W*,
    # W_fixed and W*_fresh (the oracle's path on fresh episodes, without the max over noise).
    ref = trainer.reference()
    if trainer.oracle_kind == "sampling":  # d > 3: no grid, the sampling oracle's reference
        return _sampling_report(trainer, cfg, used, ref, plot)
    points = trainer.oracle.points.float()  # the trainer's grid: the one its W* is solved on
    J = trainer.oracle.J
    box, sizes = trainer.box, trainer.grid_sizes
    moves = trainer.oracle.moves()
    shape = "x".join(str(n) for n in sizes)
    spacing = ", ".join(f"{float((hi - lo) / (n - 1)):g}"
                        for lo, hi, n in zip(box.low, box.high, sizes, strict=True))
    need = max(math.floor(float(h) / float(m) + 1e-9) + 2 for h, m in zip(box.half, box.max_shift_vec,
                                                                          strict=True))
    note = None if moves else (
        f"the grid oracle cannot move on this {shape} grid: its spacing "
        f"{spacing} is at least twice upper.max_shift={cfg.upper.max_shift}, so every shift "
        f"snaps back to its own grid point and W* equals W_fixed; use the run's own grid "
        f"(no --grid) or --grid >= {need}")
    if note:
        print(f"warning: {note}", file=sys.stderr)
    batch = trainer.collect(deterministic=True)
    lam = cfg.upper.upper_discount
    w_star, w_fixed = trainer.oracle.values_at_reset(cfg.upper.reset_mode, cfg.upper.start_config)
    upper_return = float(trainer.discounted_return(batch, lam).mean())
    # W* and W_fixed at the lanes' realized start configurations (as the path starts there).
    starts = trainer.oracle.snap(batch["target"][:, 0])
    path_targets = torch.cat([batch["target"][:, :1], batch["next", "target"]], 1)
    worst = int(J.argmin())
    best = int(J.argmax())
    out = {
        "checkpoint": used,
        "iteration": trainer.iteration,
        "names": list(box.names),
        "grid": [{**{n: float(x) for n, x in zip(box.names, p, strict=True)}, "J": float(j)}
                 for p, j in zip(points, J, strict=True)],
        "worst_case": {"J": float(J[worst]), "target": points[worst].tolist()},
        "best_case": {"J": float(J[best]), "target": points[best].tolist()},
        **_path(batch, path_targets),
        "upper_return": upper_return,
        "grid_size": trainer.grid_n,
        "grid_sizes": list(sizes),
        "grid_oracle_moves": moves,
        "grid_oracle_note": note,
        "grid_oracle_W_star": float(trainer.oracle.W_star[starts].mean()),
        "grid_oracle_W_fixed": float(trainer.oracle.W_fixed[starts].mean()),
        "grid_oracle_at_reset": {"W_star": w_star, "W_fixed": w_fixed,
                                 "W_star_fresh": ref["oracle_W_star_fresh"]},
        "J_grid_stderr": ref.get("J_grid_stderr"),
        "J_grid_neighbour_diff": ref["J_grid_neighbour_diff"],
    }
    out["normalized_score"] = normalized_score(upper_return, out["grid_oracle_W_fixed"],
                                               out["grid_oracle_W_star"])
    out["normalized_score_fresh"] = normalized_score(upper_return, w_fixed, ref["oracle_W_star_fresh"])
    if plot:
        png = os.path.join(os.path.dirname(os.path.abspath(used)), f"evaluate_{trainer.iteration:08d}.png")
        out["picture"] = save_figure(trainer.trajectory_figure(batch), png)
    return out


def _path(batch, path_targets) -> dict:
    return {"path": [{"targets": path_targets[i].tolist(),
                      "J": batch["next", "J"][i].squeeze(-1).tolist(),
                      "R": batch["next", "raw_reward"][i].squeeze(-1).tolist()}
                     for i in range(batch.shape[0])]}


def _sampling_report(trainer, cfg, used, ref, plot) -> dict:
    """More than GRID_ORACLE_MAX_DIM dimensions: the sampling oracle's reference (a
    reference, not an optimum) beside the configurator's deterministic path."""
    batch = trainer.collect(deterministic=True)
    upper_return = float(trainer.discounted_return(batch, cfg.upper.upper_discount).mean())
    path_targets = torch.cat([batch["target"][:, :1], batch["next", "target"]], 1)
    out = {"checkpoint": used, "iteration": trainer.iteration, "names": list(trainer.box.names),
           **_path(batch, path_targets), "upper_return": upper_return,
           "oracle": "sampling (cross-entropy search: a reference, not an optimum)",
           "grid_oracle_at_reset": {"W_star": ref["oracle_W_star"], "W_fixed": ref["oracle_W_fixed"],
                                    "W_star_fresh": ref["oracle_W_star_fresh"]},
           "grid_oracle_W_star": ref["oracle_W_star"], "grid_oracle_W_fixed": ref["oracle_W_fixed"],
           "grid_oracle_note": None, "J_grid_stderr": None,
           "J_grid_neighbour_diff": float("nan")}
    out["normalized_score"] = normalized_score(upper_return, ref["oracle_W_fixed"], ref["oracle_W_star"])
    out["normalized_score_fresh"] = normalized_score(upper_return, ref["oracle_W_fixed"],
                                                     ref["oracle_W_star_fresh"])
    if plot:
        png = os.path.join(os.path.dirname(os.path.abspath(used)), f"evaluate_{trainer.iteration:08d}.png")
        out["picture"] = save_figure(trainer.trajectory_figure(batch), png)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("path", type=path_arg, help="a run folder or a checkpoint file")
    ap.add_argument("--grid", type=count(2, MAX_GRID_AXIS), default=None,
                    help="grid points per axis (>= 2); default: the run's own grid")
    ap.add_argument("--episodes", type=count(1, MAX_EPISODES), default=None,
                    help="evaluation episodes per grid point; default: the run's reference_episodes")
    ap.add_argument("--phase-frames", "--inner-frames", dest="phase_frames", type=count(), default=0,
                    help="N: inner frames per lane per outer step along the path "
                         "(--inner-frames: its former name)")
    ap.add_argument("--executor", choices=("serial", "ray"), default="serial",
                    help="where the lane groups run (default serial; never the checkpoint's)")
    ap.add_argument("--ray-address", default=None,
                    help='with --executor ray: null (a local Ray), "auto" or HOST:PORT')
    ap.add_argument("--device", default="auto",
                    help="device of the learners (default auto: CUDA when present)")
    ap.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                    help="a module of the run's own code to import (the run's plugins and its "
                         "configurator's module; never imported from the checkpoint)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    quiet_libraries()
    try:
        out = evaluate(a.path, a.grid, a.phase_frames, not a.no_plot, a.episodes, a.executor,
                       a.ray_address, a.device, tuple(a.plugin))
    except (ValueError, ConfigError, CheckpointError, FileNotFoundError, ConnectionError) as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(json_safe(out), indent=2, allow_nan=False))  # strict JSON: NaN as null
        return 0
    print(f"checkpoint {out['checkpoint']} (outer iteration {out['iteration']})")
    if out.get("grid") and len(out["names"]) == 2:
        a0, a1 = out["names"]
        print(f"J on the {'x'.join(map(str, out['grid_sizes']))} grid (rows: {a1} from top, "
              f"columns: {a0}):")
        g = {(round(p[a0], 6), round(p[a1], 6)): p["J"] for p in out["grid"]}
        xs = sorted({k[0] for k in g})
        ys = sorted({k[1] for k in g}, reverse=True)
        print("        " + "".join(f"{x:>9.3f}" for x in xs))
        for y in ys:
            print(f"{y:>8.3f}" + "".join(f"{g[(x, y)]:>9.3f}" for x in xs))
    if out.get("grid"):
        print(f"worst-case J {out['worst_case']['J']:.4f} at {out['worst_case']['target']}; "
              f"best {out['best_case']['J']:.4f} at {out['best_case']['target']} "
              f"({' '.join(out['names'])})")
    else:
        print(f"reference: {out['oracle']}")
    for i, p in enumerate(out["path"]):
        pts = " -> ".join("(" + ", ".join(f"{x:.3f}" for x in t) + ")" for t in p["targets"])
        print(f"lane {i}: {pts}; J " + ", ".join(f"{j:.3f}" for j in p["J"]))
    print(f"upper return (discounted) {out['upper_return']:.4f}; grid oracle W* "
          f"{out['grid_oracle_W_star']:.4f}, fixed configuration W_fixed "
          f"{out['grid_oracle_W_fixed']:.4f}; normalized score {out['normalized_score']:.3f}")
    at = out["grid_oracle_at_reset"]
    print(f"at the reset configuration: W* {at['W_star']:.4f}, W* on fresh episodes "
          f"{at['W_star_fresh']:.4f} (bias of the max over noise {at['W_star'] - at['W_star_fresh']:+.4f}), "
          f"W_fixed {at['W_fixed']:.4f}; normalized score against the fresh W* "
          f"{out['normalized_score_fresh']:.3f}")
    if out["J_grid_stderr"] is not None and math.isfinite(out["J_grid_stderr"]):
        print(f"J's standard error on the grid (median) {out['J_grid_stderr']:.4f}, "
              f"|J difference| between neighbouring cells (median) {out['J_grid_neighbour_diff']:.4f}")
    if out["grid_oracle_note"]:
        print(f"note: {out['grid_oracle_note']}")
    if "picture" in out:
        print(f"picture: {out['picture']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
