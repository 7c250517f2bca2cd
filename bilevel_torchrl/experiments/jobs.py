"""Experiment scripts' runs of scripts/train_bilevel.py, one process each: resumable (a
finished run is skipped, a cut one resumed by the caller), ``jobs`` at a time."""

from __future__ import annotations

import json
import os
import subprocess
import time


def finished(folder: str) -> bool:
    """Whether the run in ``folder`` ran all its iterations (a stopped run writes its summary
    too, with ``stopped_early``)."""
    path = os.path.join(folder, "summary.json")
    if not os.path.exists(path):
        return False
    with open(path) as f:
        s = json.load(f)
    return not s.get("stopped_early") and s.get("partial") is None


def launch(args: list[str], folder: str, cwd: str) -> subprocess.Popen:
    """``args`` as a process in ``cwd``, its output appended to <folder>/stdout.log; the
    process carries ``folder``, its start time ``t0`` and its ``log``."""
    os.makedirs(folder, exist_ok=True)
    log = open(os.path.join(folder, "stdout.log"), "a")
    p = subprocess.Popen(args, cwd=cwd, stdout=log, stderr=subprocess.STDOUT)
    p.folder, p.t0, p.log = folder, time.perf_counter(), log
    return p


def run_in_turn(todo: list, start, finish, jobs: int = 1) -> None:
    """``start(*item)`` (a process, or None for a run already done) for each item of
    ``todo``, ``jobs`` at a time, each ended by ``finish(process)`` in turn."""
    todo, running = list(todo), []
    while todo or running:
        while todo and len(running) < jobs:
            proc = start(*todo.pop(0))
            if proc is not None:
                running.append(proc)
        if running:
            finish(running.pop(0))
