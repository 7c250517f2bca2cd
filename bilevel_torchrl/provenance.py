"""Where a figure came from: the software and the CPU behind a measurement, and the lock.

Every CSV the project writes goes through :func:`bilevel_torchrl.records.atomic_write_csv`,
which gives each row a ``measured_on`` column (the id of the environment that measured it; a row
that already names one keeps it; a row derived from runs of several names each, " + " between)
and records each id in ``environments.json`` beside the CSV. The same numbers come out of one
seed only on one such environment: MKL and torch pick other code paths per CPU
(docs/benchmarks.md, "Environments").

:func:`lock_mismatches` compares the installed distributions with the lock files
(``requirements.lock``, ``requirements-torch.lock``; ``make lock`` writes them).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import sysconfig
from importlib import metadata

PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy")
# the settings that select other arithmetic on the same CPU (docs/benchmarks.md)
ARITHMETIC_VARS = ("MKL_CBWR", "ATEN_CPU_CAPABILITY")
LOCKS = ("requirements.lock", "requirements-torch.lock")
ENVIRONMENTS = "environments.json"
COLUMN = "measured_on"   # the CSV column that names a row's environment
UNRECORDED = "unrecorded"   # the id of rows written before environments were recorded


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """The software and hardware a measurement of this process depends on: python, the six
    packages of :data:`PACKAGES`, the CPU model, its core count and instruction set as torch
    sees it, the arithmetic settings that were set, and the accelerator if any."""
    import torch

    env = {"python": platform.python_version()}
    env.update({p: _version(p) for p in PACKAGES})
    env["cpu"] = cpu_model()
    env["cores"] = os.cpu_count()
    env["cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    env["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
    for v in ARITHMETIC_VARS:
        if os.environ.get(v):
            env[v] = os.environ[v]
    return env


def environment_id(env: dict) -> str:
    """A short, stable id of ``env`` (a hash of its sorted JSON)."""
    return hashlib.sha256(json.dumps(env, sort_keys=True).encode()).hexdigest()[:10]


_CURRENT: tuple[str, dict] | None = None


def current() -> tuple[str, dict]:
    """``(id, environment())`` of this process, computed once."""
    global _CURRENT
    if _CURRENT is None:
        env = environment()
        _CURRENT = (environment_id(env), env)
    return _CURRENT


def read_environments(folder: str) -> dict[str, dict]:
    """The ``environments.json`` of ``folder`` (``{}`` when there is none)."""
    path = os.path.join(folder, ENVIRONMENTS)
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


def read_back(rows: list[dict]) -> list[dict]:
    """Rows read back from a CSV, to be written again: one without an environment (written
    before environments were recorded) names :data:`UNRECORDED`, so that whoever writes it
    again does not claim it as its own measurement."""
    return [r if r.get(COLUMN) else {**r, COLUMN: UNRECORDED} for r in rows]


def tag_rows(rows: list[dict], folder: str) -> tuple[list[dict], dict | None]:
    """``rows`` with a ``measured_on`` column (a row that names one keeps it), and the new
    contents of ``folder``'s ``environments.json`` when this process's environment must be
    added to it (else None)."""
    ident, env = current()
    rows = [r if r.get(COLUMN) else {**r, COLUMN: ident} for r in rows]
    known = read_environments(folder)
    if any(r[COLUMN] == ident for r in rows) and known.get(ident) != env:
        return rows, {**known, ident: env}
    return rows, None


# ------------------------------------------------------------------ the lock
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def canonical(name: str) -> str:
    """A distribution's name as PEP 503 compares it."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: str) -> dict[str, str]:
    """``{name: version}`` of every ``name==version`` line of a requirements file."""
    out = {}
    with open(path) as f:
        for line in f:
            m = _PIN.match(line)
            if m:
                out[canonical(m.group(1))] = m.group(2)
    return out


def installed() -> dict[str, str]:
    """``{name: version}`` of every distribution installed into this interpreter's
    environment (what ``pip freeze`` lists; not the copies a package vendors on ``sys.path``,
    as Ray does)."""
    paths = sorted({sysconfig.get_paths()[k] for k in ("purelib", "platlib")})
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions(path=paths)}


def lock_mismatches(root: str, have: dict[str, str] | None = None,
                    ignore=("bilevel-torchrl", "pip")) -> list[str]:
    """Each difference between the installed distributions (``have``, default
    :func:`installed`) and the lock files under ``root``, one line each: a locked package
    missing or at another version, or one installed that no lock names. A torch build other
    than the locked one (``make ... TORCH=``, a CUDA build) is reported only when its release
    differs, and the packages that build requires are not counted as extra."""
    want: dict[str, str] = {}
    for name in LOCKS:
        want.update(read_lock(os.path.join(root, name)))
    have = dict(installed() if have is None else have)
    for n in ignore:
        have.pop(n, None)
    out = []
    public = lambda v: v.split("+", 1)[0]  # noqa: E731
    torch_build = "torch" in have and "torch" in want and have["torch"] != want["torch"]
    for name, v in sorted(want.items()):
        got = have.get(name)
        if got is None:
            out.append(f"{name}: locked at {v}, not installed")
        elif got != v and not (name == "torch" and public(got) == public(v)):
            out.append(f"{name}: locked at {v}, installed {got}")
    extra = set(have) - set(want)
    if torch_build:
        extra -= {canonical(re.split(r"[\s;<>=!~\[(]", r, maxsplit=1)[0])
                  for r in (metadata.requires("torch") or [])}
    out += [f"{name}: installed {have[name]}, in no lock file" for name in sorted(extra)]
    return out
