"""Evaluate a bi-level checkpoint: J on a grid of targets, the configurator's path, the worst case.

    python scripts/evaluate.py runs/bilevel                   # newest good checkpoint of a run
    python scripts/evaluate.py runs/bilevel/checkpoints/ckpt_00000012.pt --grid 7 --json
    python scripts/evaluate.py runs/bilevel --inner-frames 250  # let the agent train along the path

Reports J (deterministic inner evaluation) at every point of a grid over the
target box, the configurator's deterministic path from each lane's reset
configuration (targets, J, upper rewards), and the worst-case J over the grid
(the robustness figure: what an adversarial configurator could do). Writes a
PNG of the path over the J heatmap next to the checkpoint unless --no-plot.
With --inner-frames 0 (default) the agent does not train during the path.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import torch

from bilevel_torchrl.checkpoint import CheckpointError, load_latest
from bilevel_torchrl.config import ConfigError, load_config
from bilevel_torchrl.envs.oracles import grid_points
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.plotting import save_figure


def evaluate(path: str, grid: int = 5, inner_frames: int = 0, plot: bool = True) -> dict:
    state, used, skipped = load_latest(path)
    for s in skipped:
        print(f"warning: skipped checkpoint: {s}", file=sys.stderr)
    if not isinstance(state, dict) or state.get("kind") != "bilevel_torchrl.NestedTrainer":
        raise CheckpointError(f"{used}: not a train_bilevel.py checkpoint")
    raw = state["config"]
    raw["trainer"] = dict(raw["trainer"], progress=False, tensorboard=False, oracle_grid=grid)
    raw["upper"] = dict(raw["upper"], inner_frames=inner_frames)
    cfg = load_config(raw)
    run_dir = os.path.dirname(os.path.dirname(os.path.abspath(used)))
    trainer = make_trainer(dataclasses.replace(cfg, run_dir=run_dir))
    trainer.run_dir = None  # evaluation writes no checkpoints
    trainer.load_state_dict(dict(state, grid_J=None), run_dir)  # the grid is re-evaluated below
    points = grid_points(grid, cfg.upper.bounds).float()
    J = trainer.executor.evaluate_at(points, cfg.trainer.eval_episodes)
    trainer.grid.refresh(J)
    batch = trainer.collect(deterministic=True)
    lam = cfg.upper.upper_discount
    path_targets = torch.cat([batch["target"][:, :1], batch["next", "target"]], 1)
    worst = int(J.argmin())
    best = int(J.argmax())
    out = {
        "checkpoint": used,
        "iteration": trainer.iteration,
        "grid": [{"x": float(p[0]), "y": float(p[1]), "J": float(j)} for p, j in zip(points, J, strict=True)],
        "worst_case": {"J": float(J[worst]), "target": points[worst].tolist()},
        "best_case": {"J": float(J[best]), "target": points[best].tolist()},
        "path": [{"targets": path_targets[i].tolist(),
                  "J": batch["next", "J"][i].squeeze(-1).tolist(),
                  "R": batch["next", "raw_reward"][i].squeeze(-1).tolist()}
                 for i in range(batch.shape[0])],
        "upper_return": float(trainer.discounted_return(batch, lam).mean()),
        "grid_oracle_W_star": float(trainer.grid.W_star[trainer.grid.snap(batch["target"][:, 0])].mean()),
    }
    if plot:
        png = os.path.join(os.path.dirname(os.path.abspath(used)), f"evaluate_{trainer.iteration:08d}.png")
        out["picture"] = save_figure(trainer.trajectory_figure(batch), png)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("path", help="a run folder or a checkpoint file")
    ap.add_argument("--grid", type=int, default=5, help="grid points per axis (>= 2)")
    ap.add_argument("--inner-frames", type=int, default=0,
                    help="inner frames per lane per outer step along the path")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.grid < 2:
            raise ValueError(f"--grid: must be >= 2, got {a.grid}")
        if a.inner_frames < 0:
            raise ValueError(f"--inner-frames: must be >= 0, got {a.inner_frames}")
        out = evaluate(a.path, a.grid, a.inner_frames, not a.no_plot)
    except (ValueError, ConfigError, CheckpointError, FileNotFoundError) as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"checkpoint {out['checkpoint']} (outer iteration {out['iteration']})")
    print(f"J on a {a.grid}x{a.grid} grid (rows: y from top, columns: x):")
    g = {(round(p["x"], 6), round(p["y"], 6)): p["J"] for p in out["grid"]}
    xs = sorted({k[0] for k in g})
    ys = sorted({k[1] for k in g}, reverse=True)
    print("        " + "".join(f"{x:>9.3f}" for x in xs))
    for y in ys:
        print(f"{y:>8.3f}" + "".join(f"{g[(x, y)]:>9.3f}" for x in xs))
    print(f"worst-case J {out['worst_case']['J']:.4f} at {out['worst_case']['target']}; "
          f"best {out['best_case']['J']:.4f} at {out['best_case']['target']}")
    for i, p in enumerate(out["path"]):
        pts = " -> ".join(f"({x:.3f}, {y:.3f})" for x, y in p["targets"])
        print(f"lane {i}: {pts}; J " + ", ".join(f"{j:.3f}" for j in p["J"]))
    print(f"upper return (discounted) {out['upper_return']:.4f}; "
          f"grid oracle W* {out['grid_oracle_W_star']:.4f}")
    if "picture" in out:
        print(f"picture: {out['picture']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
