"""The cost sweep's tables of docs/ (``scripts/sweep_cost.py``; docs/bilevel.md), rendered from
the CSVs the sweep writes. :mod:`.report` lists them in its ``TABLES``."""

from __future__ import annotations

from .cells import by_seed, fmt, median_of


def _runs(rows: list[dict], variant: str, method: str, lam: float) -> list[dict]:
    """The rows of one variant, method and lambda_cost, in seed order."""
    return by_seed([r for r in rows if r["variant"] == variant and r["method"] == method
                    and float(r["lambda_cost"]) == lam])


def _S_cell(rs: list[dict]) -> str:
    """S (final evaluation, against W*_fresh) as "median [per seed]"."""
    S = [r["normalized_score_fresh"] for r in rs]
    return f"{fmt(median_of(S), '.2f')} [{', '.join(fmt(x, '.2f') for x in S)}]"


def sweep_table(variant: str):
    """One variant of the sweep: PPO's S per lambda_cost (median and seeds) beside the grid
    oracle's, both paths' shift, the oracle's gap W*_fresh - W_fixed and its W* bias."""
    def render(data):
        summary, runs = data
        out = [["lambda_cost", "PPO S median [seeds 0, 1, 2]", "oracle S", "PPO shift (m)",
                "oracle shift (m)", "W*_fresh - W_fixed (oracle runs, median)",
                "W* bias (oracle runs)"]]
        lams = sorted({float(r["lambda_cost"]) for r in summary if r["variant"] == variant})
        for lam in lams:
            def s(method, col, lam=lam):
                (r,) = [r for r in summary if r["variant"] == variant and r["method"] == method
                        and float(r["lambda_cost"]) == lam]
                return r[col]
            ppo = _runs(runs, variant, "ppo", lam)
            orc = _runs(runs, variant, "grid_oracle", lam)
            gap = median_of(float(r["oracle_W_star_fresh"]) - float(r["oracle_W_fixed"]) for r in orc)
            out.append([
                fmt(lam, "g"),
                f"{fmt(s('ppo', 'normalized_score_fresh_p50'), '.2f')} "
                f"[{', '.join(fmt(r['normalized_score_fresh'], '.2f') for r in ppo)}]",
                fmt(s("grid_oracle", "normalized_score_fresh_p50"), ".2f"),
                fmt(s("ppo", "shift_distance_p50"), ".3f"),
                fmt(s("grid_oracle", "shift_distance_p50"), ".3f"),
                fmt(gap, ".1f"), fmt(s("grid_oracle", "W_star_bias_p50"), ".2f")])
        return out
    return render


def sweep_columns(*headers: str):
    """The continual sweep's PPO per lambda_cost, one column per CSV (``headers``): S (final
    evaluation, against W*_fresh) median [per seed]; the rows are the first CSV's lambdas."""
    def render(data):
        out = [["lambda_cost"] + [f"{h}: S median [seeds]" for h in headers]]

        def cell(rows, lam):
            rs = _runs(rows, "continual", "ppo", lam)
            return _S_cell(rs) if rs else "-"

        for lam in sorted({float(r["lambda_cost"]) for r in data[0]}):
            out.append([fmt(lam, "g")] + [cell(rows, lam) for rows in data])
        return out
    return render


sweep_levers_table = sweep_columns("PPO, levers", "PPO, former setting")
sweep_long_table = sweep_columns("PPO, levers, 80 iterations", "PPO, levers, 40 iterations",
                                  "PPO, former setting, 40 iterations")


def settings_at(lam: float, *labels: str):
    """PPO's continual runs at one lambda_cost, one row per CSV (setting ``labels``): S
    (final evaluation, against W*_fresh) median [per seed], the shift of each seed's path
    (0: it stayed put) and each seed's gap W*_fresh - W_fixed."""
    def render(data):
        out = [["setting", "S median [seeds 0, 1, 2]", "shift (m) per seed",
                "W*_fresh - W_fixed per seed"]]
        for label, rows in zip(labels, data, strict=True):
            rs = _runs(rows, "continual", "ppo", lam)
            gaps = [float(r["oracle_W_star_fresh"]) - float(r["oracle_W_fixed"]) for r in rs]
            out.append([label, _S_cell(rs),
                        ", ".join(fmt(r["shift_distance"], ".3f") for r in rs),
                        ", ".join(fmt(g, ".1f") for g in gaps)])
        return out
    return render


SWEEP = "python scripts/sweep_cost.py --jobs 2"
GRID = ("python scripts/sweep_cost.py --jobs 2 --lambdas 100 --methods ppo --variants continual "
        "--runs RUNS --out docs/sweep_grid/entE --inner-init runs/sweep_levers/inner_init/ckpt.pt "
        "-- trainer.lanes=8 sac.utd_ratio=0.25 ppo.action=grid ppo.entropy_coeff=E "
        "trainer.outer_iterations=80, for E = 0.001 (RUNS runs/sweep_long_grid; run with "
        "ppo.init_log_std=-1.0 in place of ppo.entropy_coeff=E: the grid head reads no log "
        "std, and 0.001 is the default), 0.01 and 0.03 (RUNS runs/sweep_grid_entE); and with "
        "ppo.lr=1e-3 in place of ppo.entropy_coeff=E (RUNS runs/sweep_grid_lr1e-3, --out "
        "docs/sweep_grid/lr1e-3)")
# name: (the CSVs, the command that writes them, the renderer)
SWEEPS = {
    "sweep_continual": (("docs/sweep_cost_summary.csv", "docs/sweep_cost.csv"), SWEEP,
                             sweep_table("continual")),
    "sweep_stationary": (("docs/sweep_cost_summary.csv", "docs/sweep_cost.csv"), SWEEP,
                              sweep_table("stationary")),
    "sweep_levers": (
        ("docs/sweep_levers/sweep_cost.csv", "docs/sweep_cost.csv"),
        "python scripts/sweep_cost.py --jobs 2 --lambdas 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_levers --out docs/sweep_levers -- trainer.lanes=8 "
        "sac.utd_ratio=0.25 ppo.init_log_std=-1.0", sweep_levers_table),
    "sweep_long": (
        ("docs/sweep_long/sweep_cost.csv", "docs/sweep_levers/sweep_cost.csv",
         "docs/sweep_cost.csv"),
        "python scripts/sweep_cost.py --jobs 2 --lambdas 0 10 25 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_long --out docs/sweep_long --inner-init "
        "runs/sweep_levers/inner_init/ckpt.pt -- trainer.lanes=8 sac.utd_ratio=0.25 "
        "ppo.init_log_std=-1.0 trainer.outer_iterations=80", sweep_long_table),
    "sweep_grid": (
        ("docs/sweep_grid/ent0.001/sweep_cost.csv", "docs/sweep_grid/ent0.01/sweep_cost.csv",
         "docs/sweep_grid/ent0.03/sweep_cost.csv", "docs/sweep_grid/lr1e-3/sweep_cost.csv",
         "docs/sweep_long/sweep_cost.csv"), GRID,
        settings_at(100.0, "grid head, ppo.entropy_coeff 0.001 (the default's)",
                    "grid head, ppo.entropy_coeff 0.01", "grid head, ppo.entropy_coeff 0.03",
                    "grid head, ppo.lr 1e-3 (the default's 3e-3), entropy 0.001",
                    "TanhNormal head, log std -1.0 (the table above)")),
}
