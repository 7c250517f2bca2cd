"""Where the lane groups run under ``executor: ray``: :class:`RayConfig`."""

from __future__ import annotations

from dataclasses import dataclass

from .. import _validate as v


@dataclass
class RayConfig:
    """Where the lane groups run under ``executor: ray`` (one actor per group)."""

    address: str | None = None
    """null: start a local Ray in this process; "auto": join the cluster that ``ray start``
    runs on this machine; "HOST:PORT": join that cluster's head. Checked before any work."""

    num_cpus: int = 0
    """CPUs of a local Ray started by the run (0: all of this machine's); unused when joining."""

    cpus_per_actor: float = 1.0
    """CPUs Ray reserves for each group's actor (its scheduling unit)."""

    threads_per_actor: int = 1
    """torch threads inside each group's actor (overrides ``sac.num_threads`` there; 0 keeps
    ``sac.num_threads``)."""

    def __post_init__(self):
        if self.address is not None and (not isinstance(self.address, str) or not self.address):
            raise ValueError(f"ray.address: must be null, \"auto\" or HOST:PORT, got {self.address!r}")
        self.num_cpus = v.integer("ray.num_cpus", self.num_cpus, 0, v.MAX_THREADS)
        self.cpus_per_actor = v.real("ray.cpus_per_actor", self.cpus_per_actor, low=0.0,
                                     high=v.MAX_THREADS)
        self.threads_per_actor = v.integer("ray.threads_per_actor", self.threads_per_actor, 0,
                                           v.MAX_THREADS)
