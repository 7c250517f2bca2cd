"""Cost sweep: PPO beside the grid oracle at several values of upper.lambda_cost.

Each (variant, lambda_cost, method, seed) is one nested-trainer run of the same config
(`--config-name`, Hydra overrides after `--`), followed by a final evaluation of the
trained configurator: J on the grid and the grid oracle's W* (re-evaluated on fresh
episodes too, W*_fresh) from the final inner learner, then one deterministic outer episode
per lane. The figure shows, against lambda_cost, the IQM over seeds and its 95% bootstrap CI
(rliable) of the total shift distance of that episode, its final J, its discounted upper
return and its normalized score S = (R - W_fixed) / (W*_fresh - W_fixed).

Variants (both by default):
    continual    upper.inner_reset=none: the inner learner carries on from episode to
                 episode (a non-stationary upper MDP); the configurator also sees the
                 learner's frames (upper.features=[time,frames_trained])
    stationary   upper.inner_reset=per_episode: every outer episode starts from the same
                 learner, so J depends only on the configuration sequence (as in seed 000)

Both start from one inner SAC pretrained on random targets (`--inner-init auto`: trained
once with scripts/train_sac.py into <runs>/inner_init; `--inner-init none`: fresh learners).

The runs are placed by the experiment runner (``bilevel_torchrl.experiments.runner``:
``--jobs N`` local processes, ``--ray``/``--ray-address`` Ray tasks), each in
<runs>/<variant>/lambda<value>/<method>_seed<s>, whose run_result.json is written atomically
when it is done; a rerun skips the runs that have one (a run cut short resumes from its
checkpoint), and so does a run whose row <out>/sweep_cost.csv holds under the same config
digest (measured before, here or on another machine). Each finished run's row goes into
<out>/sweep_cost.csv at once, so a grid cut short keeps it; the figure and the summary are
drawn from whatever results exist, the CSV's rows of runs whose folders are not here kept. The
pretrained inner SAC is made only when some run is to run.

    python scripts/sweep_cost.py --jobs 2                       # configs/sweep.yaml
    python scripts/sweep_cost.py --plot-only                    # figure and CSVs only
    python scripts/sweep_cost.py --from-csv --out docs          # from docs/sweep_cost.csv
    python scripts/sweep_cost.py --lambdas 0 1.45 2.3 --methods ppo grid_oracle \\
        --inner-init none --runs /tmp/sw --out /tmp/sw -- inner=analytic upper.phase_frames=0

Writes <out>/sweep_cost.csv (one row per run), <out>/sweep_cost_summary.csv (per variant,
lambda_cost, metric and method: n, IQM, median and mean [95% CI] over seeds, and P(better
than the grid oracle) [95% CI]), <out>/sweep_cost.png and a performance profile of S per
variant and method (sweep_cost_profile_<variant>_<method>.png).
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, ROOT)

from bilevel_torchrl.config import compose, split_overrides  # noqa: E402
from bilevel_torchrl.console import count, path_arg, real  # noqa: E402
from bilevel_torchrl.experiments import runner  # noqa: E402
from bilevel_torchrl.experiments.cells import earlier_rows, kept_rows  # noqa: E402
from bilevel_torchrl.experiments.inner_init import inner_init_path, resolve_inner_init  # noqa: E402
from bilevel_torchrl.experiments.intervals import (  # noqa: E402
    ci_text,
    performance_profile,
    summarize_rows,
)
from bilevel_torchrl.experiments.runner import RESULT, Run, execute, read_result  # noqa: E402
from bilevel_torchrl.records import atomic_update_csv, atomic_write_csv  # noqa: E402

METHODS = ("ppo", "grid_oracle")
LABELS = {"ppo": "PPO configurator", "grid_oracle": "grid oracle (bi-level VI)"}
VARIANTS = {
    "continual": ["upper.inner_reset=none", "upper.features=[time,frames_trained]"],
    "stationary": ["upper.inner_reset=per_episode", "upper.features=[time]"],
}
LAMBDAS = (0.0, 10.0, 25.0, 50.0, 100.0)
PANELS = (("shift_distance", "total shift distance (m)"), ("J_final", "final J"),
          ("upper_return", "upper return (discounted)"),
          ("normalized_score_fresh", "normalized score S (fresh W*)"))


# --------------------------------------------------------------------------- runs
def task_folder(runs: str, variant: str, lam: float, method: str, seed: int) -> str:
    return os.path.join(runs, variant, f"lambda{lam:g}", f"{method}_seed{seed}")


def to_run(spec: dict) -> Run:
    """A spec (folder, variant, lambda_cost, method, seed, config_name, overrides, inner_init)
    as a run of the experiment runner."""
    overrides = list(spec["overrides"]) + VARIANTS[spec["variant"]] + [
        f"upper.lambda_cost={spec['lambda_cost']}", f"trainer.configurator={spec['method']}",
        f"trainer.seed={spec['seed']}", "trainer.final_evaluation=true"]
    if spec.get("inner_init"):
        overrides.append(f"inner_init={spec['inner_init']}")
    labels = {k: spec[k] for k in ("variant", "lambda_cost", "method", "seed")}
    labels["lambda_cost"] = float(labels["lambda_cost"])
    return Run(spec["folder"], "bilevel", {"config_name": spec["config_name"],
                                           "overrides": overrides,
                                           "config_dir": spec.get("config_dir")}, labels)


def result_of(folder: str) -> dict | None:
    """One finished run's row (:func:`row_of` its record); None while it has not finished."""
    rec = read_result(folder)
    return None if rec is None else row_of(rec)


def row_of(rec: dict) -> dict:
    """A finished run's row from its record (run_result.json): its final evaluation, its grid
    labels, its counters and wall time."""
    summary = rec["result"]
    row = dict(summary["final_evaluation"] or {})
    row.update({**rec["labels"], "outer_iterations": summary["iterations"],
                "inner_frames": summary["inner_frames"],
                "train_episode_return": summary["final"].get("episode_return"),
                "wall_s": rec["wall_s"], "resumed_from": summary.get("resumed_from"),
                "config_digest": rec.get("digest")})
    return row


def run_task(spec: dict) -> dict:
    """One run and its final evaluation, here; returns its row (read back if already done)."""
    run = to_run(spec)
    execute(run.spec("local"))
    return result_of(run.folder)


def drop_checkpoints(run: Run, rec: dict) -> None:
    """A finished run's checkpoints and group files: its result is in (tens of MB per run)."""
    for sub in ("checkpoints", "groups"):
        shutil.rmtree(os.path.join(run.folder, sub), ignore_errors=True)


# --------------------------------------------------------------------- figure, CSVs
def read_results(runs: str) -> list[dict]:
    """The rows of every finished run under ``runs``."""
    return [result_of(os.path.dirname(p))
            for p in sorted(glob.glob(os.path.join(runs, "*", "lambda*", "*", RESULT)))]


#: The scores summarized per (variant, lambda_cost, method), each as IQM, median and mean
#: [95% CI] over seeds and P(PPO > grid oracle) [95% CI] (rliable).
METRICS = ("normalized_score_fresh", "normalized_score", "shift_distance", "J_final",
           "upper_return", "W_star_bias")
BASELINE = "grid_oracle"


def summarize(rows: list[dict]) -> list[dict]:
    """One row per (variant, lambda_cost, metric, method): n, IQM, median and mean [95% CI]
    over seeds, and the probability of improvement over the grid oracle (the rows sorted by
    variant, method, lambda_cost, seed, as :func:`report` gives them)."""
    keyed = sorted(rows, key=lambda r: (r["variant"], r["lambda_cost"]))
    return summarize_rows(keyed, METRICS, by=("variant", "lambda_cost"), baseline=BASELINE)


def write_csv(rows: list[dict], path: str, record_environment: bool = True) -> None:
    atomic_write_csv(rows, path, record_environment=record_environment)


class PretrainError(RuntimeError):
    """The shared inner SAC could not be pretrained (no run started)."""
    status = 2


#: A run's coordinates in sweep_cost.csv (its run_result.json's labels), and its text and
#: integer columns.
KEYS = ("variant", "lambda_cost", "method", "seed")
TEXT, INTS = ("variant", "method", "resumed_from"), ("seed", "outer_iterations", "inner_frames")


def coordinates(row: dict) -> tuple:
    """A row's run (:data:`KEYS`), whether read from the CSV (text) or from its folder."""
    return row["variant"], float(row["lambda_cost"]), row["method"], int(row["seed"])


def earlier(out: str) -> list[dict]:
    """The rows of <out>/sweep_cost.csv as written before (none when there is none)."""
    return earlier_rows(os.path.join(out, "sweep_cost.csv"), TEXT, INTS)


def plot(summary: list[dict], path: str, title: str) -> None:
    from bilevel_torchrl.plotting import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.8))
    colors = {"ppo": "tab:blue", "grid_oracle": "tab:orange"}
    styles = {"continual": "-", "stationary": "--"}
    num = lambda v: float("nan") if v in ("", None) else float(v)  # noqa: E731
    for ax, (metric, label) in zip(axes, PANELS, strict=True):
        for variant in sorted({r["variant"] for r in summary}):
            for method in METHODS:
                mine = sorted((r for r in summary if r["variant"] == variant and r["metric"] ==
                               metric and r["method"] == method), key=lambda r: r["lambda_cost"])
                if not mine:
                    continue
                x = [r["lambda_cost"] for r in mine]
                ax.plot(x, [num(r["iqm"]) for r in mine], styles.get(variant, ":"),
                        marker="o", ms=3, color=colors[method],
                        label=f"{LABELS[method]}, {variant}")
                ax.fill_between(x, [num(r["iqm_low"]) for r in mine],
                                [num(r["iqm_high"]) for r in mine], color=colors[method],
                                alpha=0.15)
        ax.set_xlabel("lambda_cost")
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, path)


def report(rows: list[dict], out: str, rows_csv: bool = True) -> None:
    """sweep_cost.csv (unless ``rows_csv`` is false: the rows came from it), the summary (a
    summary of rows: no environment of its own) and the figures."""
    os.makedirs(out, exist_ok=True)
    rows = sorted(rows, key=lambda r: (r["variant"], r["method"], r["lambda_cost"], r["seed"]))
    summary = summarize(rows)
    if rows_csv:
        write_csv(rows, os.path.join(out, "sweep_cost.csv"))
    write_csv(summary, os.path.join(out, "sweep_cost_summary.csv"), record_environment=False)
    plot(summary, os.path.join(out, "sweep_cost.png"),
         "Cost sweep: IQM and its 95% bootstrap CI over seeds")
    for r in summary:
        if r["metric"] == "normalized_score_fresh":
            poi = "" if r["poi"] == "" else f", P(> grid oracle) {ci_text(r, 2, 'poi')}"
            print(f"{r['variant']:>10} {r['method']:>11} lambda_cost {r['lambda_cost']:>7g}: "
                  f"S (fresh W*) IQM {ci_text(r)} (n = {r['n']}){poi}")
    for variant in sorted({r["variant"] for r in rows}):
        mine = [r for r in rows if r["variant"] == variant]
        for m in METHODS:
            scores = {f"lambda_cost {lam:g}": [r["normalized_score_fresh"] for r in mine
                                                if r["method"] == m and r["lambda_cost"] == lam]
                      for lam in sorted({r["lambda_cost"] for r in mine})}
            performance_profile(scores, os.path.join(out, f"sweep_cost_profile_{variant}_{m}.png"),
                                "normalized score S (fresh W*)", f"{LABELS[m]}, {variant}")
    print(f"wrote {out}/sweep_cost.csv, sweep_cost_summary.csv and sweep_cost.png")


# ---------------------------------------------------------------------------- main
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    argv, overrides = split_overrides(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="sweep")
    ap.add_argument("--lambdas", type=real(0.0), nargs="+", default=list(LAMBDAS))
    ap.add_argument("--seeds", type=count(), nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--runs", type=path_arg, default="runs/sweep_cost", help="folder of the runs and results")
    ap.add_argument("--out", type=path_arg, default="docs", help="folder of the figure and the CSVs")
    ap.add_argument("--inner-init", default="auto",
                    help="auto (pretrain once into <runs>/inner_init), none, or a checkpoint")
    ap.add_argument("--pretrain-frames", type=count(1), default=20000)
    ap.add_argument("--keep-checkpoints", action="store_true",
                    help="keep each finished run's checkpoints (tens of MB per run)")
    ap.add_argument("--plot-only", action="store_true", help="only the figure and the CSVs")
    ap.add_argument("--from-csv", action="store_true",
                    help="the summary and the figures from <out>/sweep_cost.csv (no runs)")
    runner.add_arguments(ap)
    a = ap.parse_args(argv)
    placement = runner.placement_from(a, ap)
    status = 0  # a failed run or a refused grid: its exit status, after the report
    if a.from_csv:
        path = os.path.join(a.out, "sweep_cost.csv")
        if not os.path.exists(path):
            print(f"sweep_cost.py: --from-csv: no such file {path}", file=sys.stderr)
            return 2
        report(earlier(a.out), a.out, rows_csv=False)
        return 0
    if not a.plot_only:
        from bilevel_torchrl.config import ConfigError, load_config

        try:  # every bad field, before any run starts
            cfg = load_config(compose(a.config_name, overrides))
        except ConfigError as err:
            print(f"sweep_cost.py: {err}", file=sys.stderr)
            return 2
        # the warm start's path now, for the runs' configs; it is trained only if a run needs it
        inner_init = inner_init_path(a.inner_init, cfg, a.runs)
        specs = [{"folder": task_folder(a.runs, v, lam, m, s), "variant": v, "lambda_cost": lam,
                  "method": m, "seed": s, "config_name": a.config_name, "overrides": overrides,
                  "inner_init": inner_init and os.path.abspath(inner_init)}
                 for v in a.variants for lam in a.lambdas for m in a.methods for s in a.seeds]
        keep = (lambda run, rec: None) if a.keep_checkpoints else drop_checkpoints
        csv_path = os.path.join(a.out, "sweep_cost.csv")

        def done(run, rec):
            """A finished run's row into sweep_cost.csv at once (a grid cut later keeps it)."""
            keep(run, rec)
            r = row_of(rec)  # from the record: under Ray the folder may be on another node
            os.makedirs(a.out, exist_ok=True)
            atomic_update_csv([r], csv_path, lambda old: coordinates(old) == coordinates(r))
            print(f"{run.folder}: upper return {r['upper_return']:.3f}, shift "
                  f"{r['shift_distance']:.3f}, S {r['normalized_score_fresh']} "
                  f"({rec['wall_s']:.0f} s)", flush=True)

        def pretrain():
            try:
                resolve_inner_init(a.inner_init, cfg, a.runs, a.pretrain_frames, ROOT)
            except subprocess.CalledProcessError as err:
                raise PretrainError(f"pretraining the inner SAC failed (exit status "
                                    f"{err.returncode})") from None

        try:
            runner.run_grid([to_run(s) for s in specs], placement, on_result=done,
                            recorded=runner.recorded_in(earlier(a.out), KEYS), prepare=pretrain)
        except (PretrainError, runner.GridError) as err:
            # the rows done() wrote stand; the summary and figures follow them below
            print(f"sweep_cost.py: {err}", file=sys.stderr)
            status = err.status
    rows = read_results(a.runs)
    rows = kept_rows(earlier(a.out), rows, KEYS) + rows  # runs whose folders are not here
    if not rows:
        print(f"no finished runs under {a.runs}", file=sys.stderr)
        return status or 1
    report(rows, a.out)
    return status


if __name__ == "__main__":
    sys.exit(main())
