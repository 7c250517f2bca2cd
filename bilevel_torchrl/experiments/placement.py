"""Where a grid's runs go (:class:`Placement`) and the command-line options every experiment
script takes for it; :mod:`.runner` places the runs."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from .._validate import MAX_THREADS
from ..console import count, real


@dataclass
class Placement:
    """Where the runs go: ``jobs`` local processes at a time, or (``ray``) Ray tasks of
    ``cpus_per_run`` CPUs on a local Ray of ``jobs`` CPUs or the cluster at ``ray_address``."""

    jobs: int = 1
    ray: bool = False
    ray_address: str | None = None
    cpus_per_run: float = 1.0

    def __post_init__(self):
        if not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"--jobs: must be an integer >= 1, got {self.jobs!r}")
        if not self.cpus_per_run > 0:
            raise ValueError(f"--cpus-per-run: must be > 0, got {self.cpus_per_run!r}")
        if self.ray_address is not None:
            self.ray = True

    def describe(self) -> str:
        """Where the runs go, in words."""
        if not self.ray:
            return "one at a time in this process" if self.jobs == 1 else \
                f"{self.jobs} local processes at a time"
        where = self.ray_address or f"a local Ray of {self.jobs} CPUs"
        return f"Ray tasks of {self.cpus_per_run:g} CPUs on {where}"

    @property
    def kind(self) -> str:
        return "ray" if self.ray else "local"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The placement options every experiment script takes."""
    g = parser.add_argument_group("placement (bilevel_torchrl.experiments.runner)")
    g.add_argument("--jobs", type=count(1, MAX_THREADS), default=1,
                   help="runs at a time as local processes (with --ray: the local Ray's CPUs)")
    g.add_argument("--ray", action="store_true", help="the runs as tasks of a local Ray")
    g.add_argument("--ray-address", default=None,
                   help="HOST:PORT or auto: the runs as tasks of that Ray cluster")
    g.add_argument("--cpus-per-run", type=real(0.0, MAX_THREADS), default=1.0, help="CPUs of each Ray task")


def placement_from(args: argparse.Namespace, parser: argparse.ArgumentParser | None = None
                   ) -> Placement:
    """The :class:`Placement` of parsed :func:`add_arguments` options (a bad value: the
    parser's error, exit 2)."""
    try:
        return Placement(jobs=args.jobs, ray=args.ray, ray_address=args.ray_address,
                         cpus_per_run=args.cpus_per_run)
    except ValueError as err:
        if parser is None:
            raise
        parser.error(str(err))


def arguments_of(args: argparse.Namespace) -> list[str]:
    """The :func:`add_arguments` options of ``args`` as a command line (for a script that
    hands its grid's placement on to another)."""
    out = ["--jobs", str(args.jobs), "--cpus-per-run", f"{args.cpus_per_run:g}"]
    if args.ray:
        out.append("--ray")
    if args.ray_address:
        out += ["--ray-address", args.ray_address]
    return out
