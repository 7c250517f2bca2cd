"""Exact bi-level value iteration on two example instances.

Solves the configurable gridworld (the configurator moves the goal at a cost)
and a random Dirichlet bi-level MDP; prints J, W and Theta per configuration,
and saves a picture of the optimal configuration policy.

    python scripts/bilevel_vi.py                      # tables + runs/bilevel_vi/policy.png
    python scripts/bilevel_vi.py --json               # machine-readable
    python scripts/bilevel_vi.py --cost 0.05 --lam 0.95 --out /tmp/vi
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch

from bilevel_torchrl._validate import MAX_GRID_AXIS
from bilevel_torchrl.console import count, path_arg, real
from bilevel_torchrl.plotting import pyplot, save_figure
from bilevel_torchrl.tabular import (
    bilevel_value_iteration,
    configurable_gridworld,
    random_bilevel_mdp,
)

ARROWS = {"stay": (0, 0), "up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}


def solve(mdp, shift_names):
    res = bilevel_value_iteration(mdp, tol=1e-12)
    rows = []
    for i in range(mdp.num_configs):
        b = int(res.upper.policy[i])
        rows.append(dict(config=mdp.names[i], J=float(res.lower.returns[i]),
                         W=float(res.upper.values[i]), theta=shift_names[b]))
    return res, rows


def print_table(title, rows, file=sys.stdout):
    print(f"\n{title}", file=file)
    print(f"{'config':>8} {'J':>10} {'W':>10}  Theta", file=file)
    for r in rows:
        print(f"{r['config']:>8} {r['J']:>10.4f} {r['W']:>10.4f}  {r['theta']}", file=file)


def save_picture(path, grid, grid_res, rand_rows, lam):
    plt = pyplot()
    size, cells = grid.info["size"], grid.info["cells"]
    J = torch.full((size, size), float("nan"))
    for k, (i, j) in enumerate(cells):
        J[i, j] = grid_res.lower.returns[k]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.6))
    im = ax0.imshow(J.numpy(), cmap="viridis")
    fig.colorbar(im, ax=ax0, label="J (lower-level return of the goal)")
    for k, (i, j) in enumerate(cells):
        name = grid.info["shift_names"][int(grid_res.upper.policy[k])]
        dx, dy = ARROWS[name]
        if name == "stay":
            ax0.plot(j, i, "wo", ms=6)
        else:
            ax0.arrow(j - 0.25 * dx, i + 0.25 * dy, 0.4 * dx, -0.4 * dy, head_width=0.15,
                      color="w", length_includes_head=True)
    for i, j in grid.info["walls"]:
        ax0.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color="0.3"))
    ax0.set_title("Gridworld: optimal goal moves Theta (dot = stay)")
    ax0.set_xticks(range(size))
    ax0.set_yticks(range(size))
    x = range(len(rand_rows))
    ax1.bar([i - 0.2 for i in x], [r["J"] for r in rand_rows], 0.4, label="J")
    ax1.bar([i + 0.2 for i in x], [(1 - lam) * r["W"] for r in rand_rows], 0.4,
            label="(1 - lambda) W")
    ax1.set_xticks(list(x), [f"{r['config']}\n->{r['theta']}" for r in rand_rows], fontsize=8)
    ax1.set_title("Random bi-level MDP: J, W and Theta per configuration")
    ax1.legend()
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--size", type=count(2, MAX_GRID_AXIS), default=5, help="gridworld side")
    ap.add_argument("--slip", type=real(0.0, 1.0), default=0.1, help="gridworld slip probability")
    ap.add_argument("--gamma", type=real(0.0, 1.0, high_open=True), default=0.9,
                    help="lower-level discount")
    ap.add_argument("--lam", type=real(0.0, 1.0, high_open=True), default=0.8,
                    help="upper-level discount lambda")
    ap.add_argument("--cost", type=real(0.0), default=0.1, help="cost per goal move (lambda_cost)")
    ap.add_argument("--config-noise", type=real(0.0, 1.0), default=0.0,
                    help="probability that a goal move lands on a random shift (a stochastic Q)")
    ap.add_argument("--seed", type=count(), default=0, help="seed of the random instance")
    ap.add_argument("--out", type=path_arg, default="runs/bilevel_vi", help="folder of the picture")
    ap.add_argument("--json", action="store_true", help="print JSON instead of tables")
    a = ap.parse_args(argv)

    grid = configurable_gridworld(size=a.size, slip=a.slip, gamma=a.gamma, lam=a.lam,
                                  cost_per_move=a.cost, config_noise=a.config_noise)
    grid_res, grid_rows = solve(grid, grid.info["shift_names"])
    rand = random_bilevel_mdp(m=8, S=6, A=3, B=3, gamma=a.gamma, lam=a.lam, seed=a.seed)
    rand_res, rand_rows = solve(rand, [f"b{b}" for b in range(rand.num_shifts)])
    os.makedirs(a.out, exist_ok=True)
    png = os.path.join(a.out, "policy.png")
    save_picture(png, grid, grid_res, rand_rows, a.lam)
    out = {
        "gridworld": {"configs": grid_rows, "lower_iterations": int(grid_res.lower.iterations.max()),
                      "upper_iterations": grid_res.upper.iterations},
        "random": {"configs": rand_rows, "lower_iterations": int(rand_res.lower.iterations.max()),
                   "upper_iterations": rand_res.upper.iterations},
        "picture": png,
    }
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        print_table(f"Configurable gridworld {a.size}x{a.size} (goal cell 'row,col'), "
                    f"gamma={a.gamma}, lambda={a.lam}, cost={a.cost}", grid_rows)
        print_table(f"Random bi-level MDP (m=8, S=6, A=3, B=3, seed={a.seed})", rand_rows)
        print(f"\npicture of the optimal configuration policy: {png}")
    return out


if __name__ == "__main__":
    try:
        main()
    except ValueError as err:  # bad input: one clear line, no traceback
        print(f"bilevel_vi.py: error: {err}", file=sys.stderr)
        sys.exit(2)
