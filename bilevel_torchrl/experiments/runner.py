"""The one experiment runner: a grid of runs, each in its own folder, resumable, placed as local
processes or as Ray tasks.

An experiment script declares its grid once, as a list of :class:`Run` (a task of
:data:`TASKS` by name, its keyword arguments, its folder, its labels: setting, seed, ...), and
hands it to :func:`run_grid` with a :class:`Placement`:

- ``--jobs N``: N runs at a time, each a fresh Python process
  (``python -m bilevel_torchrl.experiments.runner <folder>/run_spec.json``); ``--jobs 1``
  (the default): one after another in this process;
- ``--ray`` (a local Ray of ``--jobs`` CPUs) or ``--ray-address HOST:PORT`` (a cluster): each
  run a Ray task of ``--cpus-per-run`` CPUs.

Either way a run is :func:`execute` of the same spec: its task's result goes to
``<folder>/run_result.json`` (atomic) when the task returns, and a run that has one is skipped
by the next call (unless it is asked again with other arguments); a run cut before that is
started again, and its task resumes it from its own checkpoints. A ``bilevel`` run's result
keeps the digest of its composed config: one finished under a config file since edited is
refused with the grid (:class:`GridConfigError`), never taken for the new config's run nor
resumed into it. Both placements give a run
the same number of torch threads, so a grid gives the same numbers either way (the tests
show it on a small grid). A failed run does not stop
the others; :func:`run_grid` raises :class:`GridError` naming each failed folder and its log
after the rest have finished. A run stopped by a signal (its checkpoint kept) stops the grid:
no run starts after it, and the ones running end theirs.

A spec names its task by name only: nothing in a spec file is imported.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from ..records import atomic_write_json, json_safe, read_json
from .placement import Placement, add_arguments, arguments_of, placement_from

__all__ = ["Placement", "Run", "GridError", "GridConfigError", "StaleResult", "add_arguments",
           "arguments_of", "placement_from", "execute", "read_result", "Recorded", "recorded_in",
           "run_grid"]

SPEC = "run_spec.json"      # what the run is: written by the runner before it starts
RESULT = "run_result.json"  # what it gave: written when its task returns
LOG = "stdout.log"          # its output, appended to by every start


def _tasks() -> dict[str, Callable]:
    """The tasks a run may name, imported on first use (a worker imports only its own)."""
    from . import tasks

    return {"bilevel": tasks.bilevel, "curve": tasks.curve, "offline_data": tasks.offline_data}


#: The task names a :class:`Run` may use.
TASKS = ("bilevel", "curve", "offline_data")
STOPPED = 3  # a local run's exit status when a stop signal ended it before its end


class GridError(RuntimeError):
    """Some runs of a grid failed (the others finished); ``failed`` holds their folders.
    ``status``: the exit status a script gives."""

    status = 1
    what = "failed (rerun the same command to retry them; the others are kept)"

    def __init__(self, failed: list[tuple[str, str]], total: int):
        self.failed = failed
        lines = "\n".join(f"  {folder}: {why}" for folder, why in failed)
        super().__init__(f"{len(failed)} of {total} runs {self.what}:\n{lines}")


class GridConfigError(GridError):
    """Runs whose config is bad, found before any run of the grid starts."""

    status = 2
    what = "have a bad config; none was started"


@dataclass
class Run:
    """One cell of a grid: ``task`` (a name of :data:`TASKS`) called with ``kwargs`` (plain
    JSON data) in ``folder``; ``labels`` are its coordinates (setting, seed, ...), kept in its
    result; ``threads`` its torch threads wherever it runs."""

    folder: str
    task: str
    kwargs: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)
    threads: int = 1
    #: the digest of a ``bilevel`` run's composed config, set by :func:`run_grid`
    digest: str | None = None

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"task: must be one of {list(TASKS)}, got {self.task!r}")
        self.folder = os.path.abspath(self.folder)

    def spec(self, placement: str) -> dict:
        return {"folder": self.folder, "task": self.task, "kwargs": self.kwargs,
                "labels": self.labels, "threads": self.threads, "placement": placement,
                "digest": self.digest}


# ------------------------------------------------------------------------------ results
def read_result(folder: str) -> dict | None:
    """A run folder's ``run_result.json`` (``{"result", "labels", "wall_s", ...}``), or None."""
    return read_json(os.path.join(folder, RESULT))


class StaleResult(RuntimeError):
    """A run finished with these arguments under another config (its file edited since)."""


def _current(rec: dict | None, kwargs: dict, digest: str | None = None) -> dict | None:
    """``rec`` when it is the result of a run of ``kwargs`` (a run asked again with other
    arguments, more iterations say, is not done: its task goes on from its folder). Raises
    :class:`StaleResult` when both carry a config digest and they differ."""
    if rec is None or rec.get("kwargs") != json_safe(kwargs):
        return None
    if digest is not None and rec.get("digest") not in (None, digest):
        raise StaleResult("finished with these arguments under another config (a config "
                          "file changed since); move that folder away or give another "
                          "--runs, so that the two runs stay apart")
    return rec


# ---------------------------------------------------------------------------- one run
def execute(spec: dict) -> dict:
    """Run one spec where this process is (a child process or a Ray worker): its task with
    its kwargs, output appended to ``<folder>/stdout.log``, then ``run_result.json``."""
    import torch

    folder = spec["folder"]
    found = _current(read_result(folder), spec["kwargs"], spec.get("digest"))
    if found is not None:
        return found
    os.makedirs(folder, exist_ok=True)
    torch.set_num_threads(int(spec["threads"]))
    fn = _tasks()[spec["task"]]
    t0 = time.perf_counter()
    # a bi-level run is told its folder and where it runs; the other tasks name their folder
    extra = {"folder": folder, "placement": spec["placement"]} if spec["task"] == "bilevel" else {}
    with open(os.path.join(folder, LOG), "a", buffering=1) as log, \
            contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        try:
            result = fn(**spec["kwargs"], **extra)
        except BaseException:
            import traceback

            traceback.print_exc()
            raise
    out = {"result": result, "labels": spec["labels"], "task": spec["task"],
           "kwargs": spec["kwargs"],
           "wall_s": time.perf_counter() - t0, "placement": spec["placement"]}
    if spec.get("digest") is not None:
        out["digest"] = spec["digest"]
    atomic_write_json(out, os.path.join(folder, RESULT))
    return out


# --------------------------------------------------------------------------- the grid
@dataclass(frozen=True)
class Recorded:
    """The runs an experiment's CSV records (:func:`recorded_in`): by their ``keys`` labels,
    as text, and their config digest."""

    keys: tuple[str, ...]
    found: frozenset

    def holds(self, run: Run) -> bool:
        return (tuple(str(run.labels[k]) for k in self.keys), run.digest) in self.found


def recorded_in(rows: list[dict], keys: Sequence[str]) -> Recorded:
    """The runs of an experiment's CSV rows, each named by its ``keys`` columns and its
    ``config_digest`` (a row without one records no run)."""
    return Recorded(tuple(keys), frozenset((tuple(str(r[k]) for k in keys), r["config_digest"])
                                           for r in rows if r.get("config_digest")))


def run_grid(runs: Sequence[Run], placement: Placement, *,
             on_result: Callable[[Run, dict], None] | None = None,
             recorded: Recorded | None = None,
             prepare: Callable[[], None] | None = None) -> dict[str, dict]:
    """Every run of ``runs`` not done before, placed as ``placement`` says; returns each
    run's result record by folder (the ones done before included). ``on_result(run, record)``
    is called as each run finishes (and for the ones done before). ``recorded``: the runs whose
    results the experiment keeps already (:func:`recorded_in` its CSV, which travels with the
    project where run folders do not): such a run is not run again, whether or not its folder
    is here; one recorded under another config digest is. ``prepare()`` is called once, after
    every config is checked and before the first run starts, and only when some run is to run
    (a warm start the runs share, say, is made only when one needs it)."""
    folders = [r.folder for r in runs]
    if len(set(folders)) != len(folders):
        dup = sorted({f for f in folders if folders.count(f) > 1})
        raise ValueError(f"runs: two runs share a folder: {dup[0]}")
    records: dict[str, dict] = {}
    todo, stale, refused = [], [], _check_configs(runs)
    kept = 0
    for r in runs:
        try:  # a folder finished under another config stops the grid, recorded or not
            rec = _current(read_result(r.folder), r.kwargs, r.digest)
        except StaleResult as err:
            stale.append((r.folder, str(err)))
            continue
        if recorded is not None and recorded.holds(r):
            kept += 1
            continue
        if rec is None:
            todo.append(r)
        else:
            records[r.folder] = rec
            if on_result:
                on_result(r, rec)
    bad = stale + [(r.folder, refused[r.folder]) for r in todo if r.folder in refused]
    if bad:
        raise GridConfigError(bad, len(runs))
    print(f"{len(runs)} runs: {len(runs) - len(todo) - kept} done before"
          + (f", {kept} recorded" if kept else "")
          + f", {len(todo)} to run ({placement.describe()})", flush=True)
    if todo and prepare is not None:
        prepare()
    failed = (_run_ray if placement.ray else _run_local)(todo, placement, records, on_result)
    if failed:
        raise GridError(failed, len(runs))
    return records


def _check_configs(runs: Sequence[Run]) -> dict[str, str]:
    """Each ``bilevel`` run's config composed and checked as the run will be, its digest set
    on the run; returns the folders of the runs whose config is refused, with the first lines
    of why (a grid starts no run until all that are to run are good)."""
    from . import tasks

    bad = {}
    for r in runs:
        if r.task != "bilevel":
            continue
        try:
            r.digest = tasks.check_bilevel(r.folder, **r.kwargs)
        except ValueError as err:  # ConfigError is one
            bad[r.folder] = " / ".join(str(err).splitlines()[1:4]).strip(" -") or str(err)
    return bad


def _finish(run: Run, records: dict, on_result) -> None:
    rec = read_result(run.folder)
    records[run.folder] = rec
    if on_result:
        on_result(run, rec)


def _run_local(todo: list[Run], p: Placement, records: dict, on_result) -> list:
    from .tasks import RunStopped

    if p.jobs == 1:  # one after another, here: no interpreter to start per run
        failed = []
        for run in todo:
            os.makedirs(run.folder, exist_ok=True)
            spec = run.spec("local")
            atomic_write_json(spec, os.path.join(run.folder, SPEC))
            try:
                execute(spec)
            except RunStopped as err:  # a stop signal: the grid stops with it
                failed.append((run.folder, f"{err}"))
                break
            except Exception as err:  # noqa: BLE001 -- one run's failure ends no other
                failed.append((run.folder, f"{type(err).__name__}: {err}; see "
                                           f"{os.path.join(run.folder, LOG)}"))
                continue
            _finish(run, records, on_result)
        return failed
    failed, running, queue = [], [], list(todo)
    try:
        _poll(queue, running, failed, p, records, on_result)
    except KeyboardInterrupt:  # the children have the signal too: let them save and end
        for _, proc in running:
            proc.wait()
        raise
    return failed


def _poll(queue, running, failed, p: Placement, records: dict, on_result) -> None:
    while queue or running:
        while queue and len(running) < p.jobs:
            run = queue.pop(0)
            os.makedirs(run.folder, exist_ok=True)
            spec_path = os.path.join(run.folder, SPEC)
            atomic_write_json(run.spec("local"), spec_path)
            cmd = [sys.executable, "-m", "bilevel_torchrl.experiments.runner", spec_path]
            running.append((run, subprocess.Popen(cmd)))
        for i, (run, proc) in enumerate(running):
            if proc.poll() is not None:
                running.pop(i)
                if proc.returncode == 0 and _current(read_result(run.folder), run.kwargs,
                                                     run.digest):
                    _finish(run, records, on_result)
                elif proc.returncode == STOPPED:  # no new run starts; the others end theirs
                    failed.append((run.folder, "stopped by a signal; rerun to resume it"))
                    queue.clear()
                else:
                    failed.append((run.folder, f"exit status {proc.returncode}; see "
                                               f"{os.path.join(run.folder, LOG)}"))
                break
        else:
            time.sleep(0.2)


def _run_ray(todo: list[Run], p: Placement, records: dict, on_result) -> list:
    if not todo:
        return []
    from ..lower import RayConfig, connect_ray

    ray = connect_ray(RayConfig(address=p.ray_address, num_cpus=p.jobs))
    task = ray.remote(num_cpus=p.cpus_per_run, max_retries=0)(execute)
    refs = {}
    for run in todo:
        os.makedirs(run.folder, exist_ok=True)
        spec = run.spec("ray")
        atomic_write_json(spec, os.path.join(run.folder, SPEC))
        refs[task.remote(spec)] = run
    from .tasks import RunStopped

    failed, pending = [], list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        run = refs[ready[0]]
        try:
            rec = ray.get(ready[0])  # the record itself: the folder may be on another node
        except Exception as err:  # noqa: BLE001 -- reported with its folder
            first = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
            failed.append((run.folder, f"{first}; see {os.path.join(run.folder, LOG)}"))
            if isinstance(err, RunStopped):  # Ray's task error subclasses the task's own
                for ref in pending:  # the queued ones never start; the running ones stop
                    ray.cancel(ref)
                pending = []
            continue
        records[run.folder] = rec
        if on_result:
            on_result(run, rec)
    return failed


def main(argv: Sequence[str] | None = None) -> int:
    """A local process's run: ``python -m bilevel_torchrl.experiments.runner SPEC``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) != 1:
        print("usage: python -m bilevel_torchrl.experiments.runner <folder>/run_spec.json",
              file=sys.stderr)
        return 2
    with open(argv[0]) as f:
        spec = json.load(f)
    if spec.get("task") not in TASKS:
        print(f"runner: task: must be one of {list(TASKS)}, got {spec.get('task')!r}",
              file=sys.stderr)
        return 2
    from .tasks import RunStopped

    try:
        execute(spec)
    except RunStopped as err:
        print(str(err), file=sys.stderr)
        return STOPPED
    except Exception as err:  # noqa: BLE001 -- the traceback is in the run's log
        print(f"{spec['folder']}: failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
