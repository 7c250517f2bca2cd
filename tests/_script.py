"""Run a project script as its own process, fast: ``run`` is ``subprocess.run(argv,
capture_output=True, text=True)`` for ``argv = [sys.executable, SCRIPT, *args]``, but the
process is a fork of this test process, which has torch, TorchRL, gymnasium and Hydra
imported already (a fresh interpreter spends about 5 s importing them, most of a smoke
run). The child is a process of its own (its own pid, exit code, signals, stdout and
stderr, working directory and environment) that runs SCRIPT as ``__main__``, as
``python SCRIPT`` does; torch's global generator starts from a fresh interpreter's seed.

A script that starts Ray must not be forked from a process that may hold a Ray of its
own: pass ``fork=False`` (a real ``python`` process), as for any other reason to want one.
A script is also run as a real process once this process has run Ray (tests/conftest.py
flags it), has started CUDA or runs torch on more than one thread (none of them survives a
fork), and for every script with ``BILEVEL_TEST_SUBPROCESS=1``.
The fork inherits this process's torch thread count (one: tests/conftest.py; a fork of a
process with a torch thread pool running could hang in its first parallel op).
"""

from __future__ import annotations

import atexit
import functools
import multiprocessing.util
import os
import resource
import runpy
import signal
import subprocess
import sys
import tempfile
import time
import traceback

import torch

from bilevel_torchrl.inner.memory import mapped_bytes

_FRESH_TORCH_SEED = 67280421310721  # torch.initial_seed() of a fresh interpreter


def _limit(extra_bytes: int | None) -> None:
    """Cap this process's address space at what it maps now plus ``extra_bytes``."""
    if extra_bytes is not None:
        cap = mapped_bytes() + int(extra_bytes)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))


def _child(argv: list[str], cwd: str | None, env: dict | None, out: int, err: int,
           extra_bytes: int | None = None) -> None:
    """In the forked child: become ``python argv[1] argv[2:]`` and never return."""
    code = 1
    sys.settrace(None)  # a tracer of the parent's (Hypothesis, coverage) is not the script's
    atexit._clear()  # the parent's exit handlers (Ray's, pytest's) are not this process's
    multiprocessing.process._children.clear()  # nor are its worker processes
    try:
        os.dup2(out, 1)
        os.dup2(err, 2)
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        sys.stdin = open(os.devnull)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL)
        if env is not None:
            os.environ.clear()
            os.environ.update(env)
        if cwd is not None:
            os.chdir(cwd)
        from hydra.core.global_hydra import GlobalHydra

        GlobalHydra.instance().clear()
        torch.manual_seed(_FRESH_TORCH_SEED)
        _limit(extra_bytes)
        script = os.path.abspath(argv[1])
        sys.argv = [script, *argv[2:]]
        sys.path[0] = os.path.dirname(script)
        runpy.run_path(script, run_name="__main__")
        code = 0
    except SystemExit as e:
        if e.code is None:
            code = 0
        elif isinstance(e.code, int):
            code = e.code
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except KeyboardInterrupt:  # python dies of the signal: return code -SIGINT
        code = -signal.SIGINT
    except BaseException:  # noqa: BLE001 -- reported as python reports an uncaught error
        traceback.print_exc()
        code = 1
    finally:
        try:  # what the interpreter does at exit: the script's exit handlers, finalizers
            atexit._run_exitfuncs()
            multiprocessing.util._exit_function()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            if code < 0:
                signal.signal(-code, signal.SIG_DFL)
                os.kill(os.getpid(), -code)
            os._exit(code)


class Forked:
    """A script running in a fork, the subset of ``subprocess.Popen`` the tests use: ``pid``,
    ``send_signal``, ``poll``, ``wait``, ``communicate`` (stdout and stderr as text, read
    when the process has ended) and ``returncode`` (``-N`` for a signal N, as Popen)."""

    def __init__(self, argv: list[str], cwd: str | None = None, env: dict | None = None,
                 extra_bytes: int | None = None):
        self.args = argv
        self._out, self._err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid = os.fork()
        if self.pid == 0:
            _child(argv, cwd, env, self._out.fileno(), self._err.fileno(), extra_bytes)
        self.returncode: int | None = None

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def poll(self) -> int | None:
        if self.returncode is None:
            done, status = os.waitpid(self.pid, os.WNOHANG)
            if done:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        t0 = time.monotonic()
        while self.poll() is None:
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.02)
        return self.returncode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        try:
            self.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            self.wait()
            raise
        out = []
        for f in (self._out, self._err):
            f.seek(0)
            out.append(f.read().decode(errors="replace"))
            f.close()
        return out[0], out[1]


def _must_spawn(argv: list[str], fork: bool) -> bool:
    """Whether to run a real interpreter instead of a fork."""
    if not fork or os.environ.get("BILEVEL_TEST_SUBPROCESS") == "1" or argv[0] != sys.executable:
        return True
    if os.environ.get("BILEVEL_TEST_RAY_USED") == "1":  # set by tests/conftest.py
        return True
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        return True
    # a torch thread pool of more than one thread does not survive a fork
    return torch.cuda.is_initialized() or torch.get_num_threads() != 1


def popen(argv: list[str], cwd: str | None = None, env: dict | None = None, fork: bool = True,
          **_ignored):
    """``subprocess.Popen(argv, stdout=PIPE, stderr=PIPE, text=True, cwd=cwd)`` of a project
    script, run in a fork (:class:`Forked`) unless ``fork=False``."""
    if _must_spawn(argv, fork):
        return subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    return Forked(argv, cwd, env)


def run(argv: list[str], cwd: str | None = None, env: dict | None = None,
        timeout: float | None = 600, check: bool = False, fork: bool = True,
        extra_bytes: int | None = None, **_ignored) -> subprocess.CompletedProcess:
    """``subprocess.run(argv, capture_output=True, text=True, cwd=cwd, env=env, ...)`` of a
    project script (``argv[0]`` is ``sys.executable``), run in a fork (see the module).
    ``extra_bytes``: the child's address space is capped (``resource.setrlimit``) at what
    it maps when it starts plus this."""
    if _must_spawn(argv, fork):
        pre = None if extra_bytes is None else functools.partial(_limit, extra_bytes)
        return subprocess.run(argv, cwd=cwd, env=env, timeout=timeout, check=check,
                              capture_output=True, text=True, preexec_fn=pre)
    p = Forked(argv, cwd, env, extra_bytes)
    try:
        out, err = p.communicate(timeout)
    except BaseException:  # a failed test (pytest-timeout, ...) leaves no child behind
        if p.poll() is None:
            p.kill()
            p.wait()
        raise
    code = p.returncode
    proc = subprocess.CompletedProcess(argv, code, out, err)
    if check:
        proc.check_returncode()
    return proc
