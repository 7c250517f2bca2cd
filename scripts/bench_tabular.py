"""Benchmark of the batched bi-level value iteration against NumPy, in one process.

Lower level: m kernels [S, A, S], H_L sweeps. Upper level: Q [m, B, m], H_U sweeps.
Baselines: a straightforward per-kernel (per-configuration) NumPy loop, and a
vectorized NumPy version over all kernels. Prints seconds, peak memory (the
process's peak RSS above its level before each run) and speed-up ratios.

    python scripts/bench_tabular.py                 # m=1024, S=64, A=4, B=8, 200 sweeps
    python scripts/bench_tabular.py --m 128 --json  # smaller, machine-readable
    python scripts/bench_tabular.py --csv docs/bench_tabular.csv  # the table of docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import torch

from bilevel_torchrl.console import count, path_arg, real
from bilevel_torchrl.records import atomic_write_csv
from bilevel_torchrl.tabular import lower_level_vi, upper_level_vi


def _rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    return 0


def measure(fn):
    """Seconds and peak-RSS increase (MiB) of one call."""
    try:  # reset the kernel's peak-RSS counter (Linux)
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    base = _rss_kib("VmRSS:")
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    peak = max(0, _rss_kib("VmHWM:") - base) / 1024
    return out, dt, peak


def numpy_lower_loop(P, r, gamma, iters):
    m, S, A, _ = P.shape
    V = np.zeros((m, S))
    for i in range(m):
        v = np.zeros(S)
        for _ in range(iters):
            v = (r + gamma * (P[i] @ v)).max(1)
        V[i] = v
    return V


def numpy_lower_vectorized(P, r, gamma, iters):
    m, S, A, _ = P.shape
    Pf = P.reshape(m, S * A, S)
    V = np.zeros((m, S))
    for _ in range(iters):
        V = (r.reshape(1, S * A) + gamma * np.matmul(Pf, V[..., None])[..., 0]).reshape(
            m, S, A).max(-1)
    return V


def numpy_upper_loop(Q, J, C, lam, iters):
    m = Q.shape[0]
    W = np.zeros(m)
    for _ in range(iters):
        x = J + lam * W
        W_new = np.empty(m)
        for p in range(m):
            W_new[p] = (Q[p] @ x - C[p]).max()
        W = W_new
    return W


def numpy_upper_vectorized(Q, J, C, lam, iters):
    m, B, _ = Q.shape
    Qf = Q.reshape(m * B, m)
    W = np.zeros(m)
    for _ in range(iters):
        W = (Qf @ (J + lam * W)).reshape(m, B).__sub__(C).max(1)
    return W


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--m", type=count(1), default=1024)
    ap.add_argument("--S", type=count(1), default=64)
    ap.add_argument("--A", type=count(1), default=4)
    ap.add_argument("--B", type=count(1), default=8)
    ap.add_argument("--iters", type=count(1), default=200)
    ap.add_argument("--gamma", type=real(0.0, 1.0, high_open=True), default=0.9)
    ap.add_argument("--lam", type=real(0.0, 1.0, high_open=True), default=0.9)
    ap.add_argument("--seed", type=count(), default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead")
    ap.add_argument("--csv", type=path_arg, default=None, help="also write the rows (and the settings) here")
    a = ap.parse_args()

    rng = np.random.default_rng(a.seed)
    P = rng.dirichlet(np.ones(a.S), size=(a.m, a.S, a.A))
    r = rng.uniform(size=(a.S, a.A))
    Q = rng.dirichlet(np.ones(a.m), size=(a.m, a.B))
    J = rng.normal(size=a.m)
    C = rng.uniform(0, 0.1, size=(a.m, a.B))
    nxt = rng.integers(0, a.m, size=(a.m, a.B))
    Pt, rt = torch.from_numpy(P), torch.from_numpy(r)
    Qt, Jt, Ct = torch.from_numpy(Q), torch.from_numpy(J), torch.from_numpy(C)
    rows = []

    def row(level, name, fn, ref=None, base=None):
        out, dt, peak = measure(fn)
        err = None if ref is None else float(np.abs(np.asarray(out) - ref).max())
        rows.append(dict(level=level, impl=name, seconds=dt, peak_mib=peak,
                         max_abs_err=err, speedup=None if base is None else base / dt))
        return out, dt

    ref, t_loop = row("lower", "numpy per-kernel loop",
                      lambda: numpy_lower_loop(P, r, a.gamma, a.iters))
    row("lower", "numpy vectorized", lambda: numpy_lower_vectorized(P, r, a.gamma, a.iters),
        ref, t_loop)
    row("lower", "torch float64, one block",
        lambda: lower_level_vi(Pt, rt, a.gamma, a.iters, chunk_size=a.m).values.numpy(),
        ref, t_loop)
    row("lower", "torch float64 (default blocks)",
        lambda: lower_level_vi(Pt, rt, a.gamma, a.iters).values.numpy(), ref, t_loop)
    P32, r32 = Pt.float(), rt.float()
    row("lower", "torch float32 (default blocks)",
        lambda: lower_level_vi(P32, r32, a.gamma, a.iters).values.double().numpy(), ref, t_loop)

    uref, u_loop = row("upper", "numpy per-configuration loop",
                       lambda: numpy_upper_loop(Q, J, C, a.lam, a.iters))
    row("upper", "numpy vectorized", lambda: numpy_upper_vectorized(Q, J, C, a.lam, a.iters),
        uref, u_loop)
    row("upper", "torch float64 dense Q",
        lambda: upper_level_vi(Qt, Jt, a.lam, a.iters, cost=Ct).values.numpy(), uref, u_loop)
    row("upper", "torch float32 dense Q",
        lambda: upper_level_vi(Qt.float(), Jt.float(), a.lam, a.iters,
                               cost=Ct.float()).values.double().numpy(), uref, u_loop)
    Qd = np.zeros_like(Q)
    np.put_along_axis(Qd, nxt[..., None], 1.0, axis=-1)
    dref, d_loop = row("upper-det", "numpy per-configuration loop (one-hot Q)",
                       lambda: numpy_upper_loop(Qd, J, C, a.lam, a.iters))
    row("upper-det", "torch index-form Q [m, B]",
        lambda: upper_level_vi(torch.from_numpy(nxt), Jt, a.lam, a.iters,
                               cost=Ct).values.numpy(), dref, d_loop)

    meta = dict(m=a.m, S=a.S, A=a.A, B=a.B, iters=a.iters, torch=torch.__version__,
                threads=torch.get_num_threads(), machine=platform.processor() or platform.machine())
    if a.csv:
        atomic_write_csv([{**x, **meta} for x in rows], a.csv)
    if a.json:
        print(json.dumps(dict(meta=meta, rows=rows), indent=2))
        return
    print(f"bi-level VI benchmark: {meta}")
    print(f"{'level':<10}{'implementation':<42}{'seconds':>9}{'peak MiB':>10}"
          f"{'max err':>10}{'speed-up':>10}")
    for x in rows:
        err = "" if x["max_abs_err"] is None else f"{x['max_abs_err']:.1e}"
        sp = "1.0x (base)" if x["speedup"] is None else f"{x['speedup']:.1f}x"
        print(f"{x['level']:<10}{x['impl']:<42}{x['seconds']:>9.3f}{x['peak_mib']:>10.1f}"
              f"{err:>10}{sp:>12}")


if __name__ == "__main__":
    main()
