"""The learner's warm-up before the first outer iteration (``trainer.warmup_frames``)."""

from __future__ import annotations

import time


def warm_up(trainer) -> None:
    """``cfg.warmup_frames`` inner frames per lane at configurations drawn uniformly over the
    box (the trainer's own generator), ``upper.phase_frames`` at each (the last phase
    shorter), without J or a configurator step; counted in the trainer's inner frames and
    ``timings["warmup"]``. A stop request ends it after the phase in progress."""
    N, total, L = trainer.upper.phase_frames, trainer.cfg.warmup_frames, trainer.cfg.lanes
    N = N or total  # N = 0 (no inner phases): one warm-up phase of all the frames
    chunks = -(-total // N)
    box = trainer.box
    targets = box.uniform(chunks * L, trainer.gen).reshape(chunks, L, box.dim)
    t0 = time.perf_counter()
    ex = trainer.executor
    ran = ex.warm_up(targets[:-1], N) if chunks > 1 else 0
    if not trainer._stop:
        ran += ex.warm_up(targets[-1:], total - (chunks - 1) * N)
    trainer.inner_frames += ran * L
    trainer.timings["warmup"] = trainer.timings.get("warmup", 0.0) + time.perf_counter() - t0
