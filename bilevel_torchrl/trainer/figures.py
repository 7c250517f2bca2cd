"""The trainer's figures: each lane's configurations over an outer episode, drawn over the
heatmap of J on the grid (2-D grid references) or against the outer step (any d)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from ..plotting import pyplot


def trajectory_figure(box, reference, kind: str, grid_sizes, batch: TensorDict, iteration: int):
    """Each lane's targets (start dot, end star) over the heatmap of the grid's J (2-D
    boxes; other dimensions: each configuration parameter against the outer step)."""
    if box.dim != 2 or kind != "grid":
        return configuration_figure(box, batch, iteration)
    plt = pyplot()
    nx, ny = grid_sizes
    J = reference.J.reshape(nx, ny).T.numpy()  # the grid is x-major
    (x0, y0), (x1, y1) = box.low.tolist(), box.high.tolist()
    fig, ax = plt.subplots(figsize=(5, 4.3))
    im = ax.imshow(J, origin="lower", extent=(x0, x1, y0, y1), cmap="viridis", aspect="auto")
    fig.colorbar(im, ax=ax, label="J (inner learner)")
    start = batch["target"][:, :1]
    path = torch.cat([start, batch["next", "target"]], 1).numpy()
    for lane in path:
        ax.plot(lane[:, 0], lane[:, 1], "w-", lw=1)
        ax.plot(lane[0, 0], lane[0, 1], "wo", ms=4)
        ax.plot(lane[-1, 0], lane[-1, 1], "r*", ms=8)
    ax.set_title(f"targets over J, iteration {iteration}")
    ax.set_xlabel("target x")
    ax.set_ylabel("target y")
    fig.tight_layout()
    return fig

def configuration_figure(box, batch: TensorDict, iteration: int):
    """Each configuration parameter of each lane against the outer step (any d)."""
    plt = pyplot()
    path = torch.cat([batch["target"][:, :1], batch["next", "target"]], 1).numpy()
    d = path.shape[-1]
    fig, axes = plt.subplots(1, d, figsize=(3.2 * d, 3.2), squeeze=False)
    for i, ax in enumerate(axes[0]):
        for lane in path:
            ax.plot(range(path.shape[1]), lane[:, i], "-o", ms=3)
        ax.set_ylim(float(box.low[i]), float(box.high[i]))
        ax.set_xlabel("outer step k")
        ax.set_title(box.names[i])
    fig.suptitle(f"configurations, iteration {iteration}")
    fig.tight_layout()
    return fig
