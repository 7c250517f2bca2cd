"""What hangs on the nested trainer's loop: progress bars, stop signals, the dashboard,
checkpoints. Each is a :class:`Callback`; the trainer fires its events in order.

Events (all receive the trainer first):

    on_run_start()                       before the first outer iteration of ``run``
    on_iteration_start()                 after the reference, before the rollout
    on_outer_step(k, result, step)       after each outer step (``upper.InnerResult``,
                                         ``upper.UpperStep``)
    on_iteration_end(stats)              after the configurator update
    on_interrupt()                       a stop request cut the iteration short
    on_run_end()                         always, last

A user callback is any object with these methods (subclass :class:`Callback` and
override what you need), passed as ``NestedTrainer(..., callbacks=[...])``.
"""

from __future__ import annotations

import torch

from ..dashboard import Dashboard
from ..signals import StopHandlers
from .persistence import write_checkpoint


class Callback:
    """No-op events; override the ones you need."""

    def on_run_start(self, trainer) -> None: ...

    def on_iteration_start(self, trainer) -> None: ...

    def on_outer_step(self, trainer, k: int, result, step) -> None: ...

    def on_iteration_end(self, trainer, stats: dict) -> None: ...

    def on_interrupt(self, trainer) -> None: ...

    def on_run_end(self, trainer) -> None: ...


def warn(msg: str) -> None:
    from tqdm.auto import tqdm

    tqdm.write(f"warning: {msg}")


class StopSignals(Callback):
    """SIGINT and SIGTERM ask the trainer to stop: the inner phase in progress ends after its
    current update (in this process or in the executor's actors), then a checkpoint."""

    def __init__(self):
        self._hook = None

    def on_run_start(self, trainer) -> None:
        self._hook = StopHandlers(trainer.request_stop).install()

    def on_run_end(self, trainer) -> None:
        if self._hook is not None:
            self._hook.restore()
        self._hook = None


class MujocoWarnings(Callback):
    """Surfaces MuJoCo's instability warnings of each inner phase."""

    def on_outer_step(self, trainer, k, result, step) -> None:
        if result.mujoco_warnings:
            warn(f"MuJoCo reported {result.mujoco_warnings} instability warning(s) in the inner "
                 f"phase of outer step {k} (iteration {trainer.iteration + 1})")


class ProgressBars(Callback):
    """tqdm bars: outer iterations and, nested, the outer steps of the current one."""

    def __init__(self):
        self.bars = None

    def on_run_start(self, trainer) -> None:
        from tqdm.auto import tqdm

        self.bars = [tqdm(total=trainer.cfg.outer_iterations, initial=trainer.iteration,
                          desc="outer iterations", position=0),
                     tqdm(total=trainer.upper.horizon, desc="  outer steps (inner phases)",
                          position=1, leave=False)]

    def on_iteration_start(self, trainer) -> None:
        self.bars[1].reset()
        if trainer.partial is not None:
            self.bars[1].update(trainer.partial["k"])

    def on_outer_step(self, trainer, k, result, step) -> None:
        self.bars[1].update(1)
        self.bars[1].set_postfix(J=f"{float(step.state.J.mean()):.3f}")

    def on_iteration_end(self, trainer, stats) -> None:
        self.bars[0].update(1)

    def on_run_end(self, trainer) -> None:
        for b in self.bars or []:
            b.close()
        self.bars = None


_COUNTERS = ("iteration", "outer_steps", "inner_frames")


class DashboardLogger(Callback):
    """TensorBoard for both levels (``dashboard.Dashboard``): inner scalars against inner
    frames after every outer step, outer scalars against outer steps after every iteration,
    the targets-over-J figure every ``trainer.figure_every`` iterations."""

    def __init__(self):
        self.dashboard: Dashboard | None = None

    def on_run_start(self, trainer) -> None:
        if self.dashboard is None:
            resumed = trainer.iteration > 0 or trainer.partial is not None
            # Steps up to the checkpoint's counters are kept; later ones (written after
            # the checkpoint by a run that then died) are purged and written again.
            self.dashboard = Dashboard(
                trainer.run_dir, purge_outer=trainer.outer_steps + 1 if resumed else None,
                purge_inner=trainer.inner_frames + 1 if resumed else None)

    def on_outer_step(self, trainer, k, result, step) -> None:
        scalars = {**result.metrics, "eval_return": float(step.state.J.mean()),
                   **{f"scores/{k}": float(val.float().mean()) for k, val in result.scores.items()}}
        if result.J_stderr is not None and bool(torch.isfinite(result.J_stderr).any()):
            scalars["J_stderr"] = float(result.J_stderr.nanmean())  # over J's episodes
        self.dashboard.log_inner(scalars, trainer.inner_frames)

    def on_iteration_end(self, trainer, stats) -> None:
        d, cfg = self.dashboard, trainer.cfg
        prefix = getattr(trainer.configurator, "log_prefix", "ppo")
        d.log_outer({k: val for k, val in stats.items()
                     if not k.startswith(f"{prefix}/") and k not in _COUNTERS}, trainer.outer_steps)
        d.log_outer(trainer.last_update, trainer.outer_steps, prefix=f"outer/{prefix}/")
        if hasattr(trainer.configurator, "histograms"):  # a teacher's buffer
            for tag, values in trainer.configurator.histograms().items():
                d.histogram(f"outer/teacher/{tag}", values, trainer.outer_steps)
        if cfg.figure_every and (trainer.iteration - 1) % cfg.figure_every == 0 \
                and (trainer.oracle_kind != "grid" or trainer.oracle.J is not None):
            d.figure("outer/targets_over_J", trainer.trajectory_figure(trainer.last_batch),
                     trainer.outer_steps)

    def on_run_end(self, trainer) -> None:
        if self.dashboard:
            self.dashboard.flush()


class Checkpointer(Callback):
    """A checkpoint after every outer iteration, and one of the iteration in progress when a
    stop request cuts it short."""

    def on_iteration_end(self, trainer, stats) -> None:
        write_checkpoint(trainer)

    def on_interrupt(self, trainer) -> None:
        write_checkpoint(trainer, partial=True)


def default_callbacks(trainer) -> list[Callback]:
    """The callbacks ``trainer.cfg`` and ``trainer.run_dir`` ask for."""
    cbs: list[Callback] = [StopSignals(), MujocoWarnings()]
    if trainer.cfg.progress:
        cbs.append(ProgressBars())
    if trainer.run_dir and trainer.cfg.tensorboard:
        cbs.append(DashboardLogger())
    if trainer.run_dir:
        cbs.append(Checkpointer())
    return cbs
