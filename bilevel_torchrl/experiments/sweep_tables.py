"""The cost sweep's tables of docs/ (``scripts/sweep_cost.py``; docs/bilevel.md), rendered from
the CSVs the sweep writes. :mod:`.report` lists them in its ``TABLES``."""

from __future__ import annotations

from .cells import by_seed, fmt, iqm_cell, poi_cell


def _runs(rows: list[dict], variant: str, method: str, lam: float) -> list[dict]:
    """The rows of one variant, method and lambda_cost, in seed order."""
    return by_seed([r for r in rows if r["variant"] == variant and r["method"] == method
                    and float(r["lambda_cost"]) == lam])


def _S(rs: list[dict]) -> list:
    return [r["normalized_score_fresh"] for r in rs]


def _gap(rs: list[dict]) -> list[float]:
    return [float(r["oracle_W_star_fresh"]) - float(r["oracle_W_fixed"]) for r in rs]


def sweep_table(variant: str):
    """One variant of the sweep per lambda_cost, over seeds: PPO's S (final evaluation,
    against W*_fresh) beside the grid oracle's, P(PPO's S > the oracle's), both paths' shift,
    the oracle's gap W*_fresh - W_fixed and its W* bias, each IQM [95% CI] (n)."""
    def render(data):
        (runs,) = data
        out = [["lambda_cost", "PPO S", "oracle S", "P(PPO S > oracle S)", "PPO shift (m)",
                "oracle shift (m)", "W*_fresh - W_fixed (oracle runs)", "W* bias (oracle runs)"]]
        lams = sorted({float(r["lambda_cost"]) for r in runs if r["variant"] == variant})
        for lam in lams:
            ppo = _runs(runs, variant, "ppo", lam)
            orc = _runs(runs, variant, "grid_oracle", lam)
            out.append([fmt(lam, "g"), iqm_cell(_S(ppo)), iqm_cell(_S(orc)),
                        poi_cell(_S(ppo), _S(orc)),
                        iqm_cell([r["shift_distance"] for r in ppo], 3),
                        iqm_cell([r["shift_distance"] for r in orc], 3),
                        iqm_cell(_gap(orc), 1), iqm_cell([r["W_star_bias"] for r in orc])])
        return out
    return render


def sweep_columns(*headers: str):
    """The continual sweep's PPO per lambda_cost, one column per CSV (``headers``): S (final
    evaluation, against W*_fresh) IQM [95% CI] (n); the rows are the first CSV's lambdas."""
    def render(data):
        out = [["lambda_cost"] + [f"{h}: S" for h in headers]]

        def cell(rows, lam):
            rs = _runs(rows, "continual", "ppo", lam)
            return iqm_cell(_S(rs)) if rs else "-"

        for lam in sorted({float(r["lambda_cost"]) for r in data[0]}):
            out.append([fmt(lam, "g")] + [cell(rows, lam) for rows in data])
        return out
    return render


sweep_long_table = sweep_columns("PPO, levers, 80 iterations", "PPO, levers, 40 iterations",
                                  "PPO, former setting, 40 iterations")


def settings_at(lam: float, *labels: str):
    """PPO's continual runs at one lambda_cost, one row per CSV (setting ``labels``): S
    (final evaluation, against W*_fresh), the shift of the path (0: it stayed put) and the
    gap W*_fresh - W_fixed, each IQM [95% CI] (n), and P(S > the last setting's)."""
    def render(data):
        out = [["setting", "S", "shift (m)", "W*_fresh - W_fixed",
                f"P(S > {labels[-1].split(' (')[0]})"]]
        last = _S(_runs(data[-1], "continual", "ppo", lam))
        for i, (label, rows) in enumerate(zip(labels, data, strict=True)):
            rs = _runs(rows, "continual", "ppo", lam)
            out.append([label, iqm_cell(_S(rs)), iqm_cell([r["shift_distance"] for r in rs], 3),
                        iqm_cell(_gap(rs), 1),
                        "-" if i == len(labels) - 1 else poi_cell(_S(rs), last)])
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
    "sweep_continual": (("docs/sweep_cost.csv",), SWEEP, sweep_table("continual")),
    "sweep_stationary": (("docs/sweep_cost.csv",), SWEEP, sweep_table("stationary")),
    "sweep_seeds": (("docs/sweep_seeds/sweep_cost.csv",),
                    "python scripts/sweep_cost.py --jobs 2 --lambdas 25 100 --variants continual "
                    "--seeds 0 1 2 3 4 5 6 7 8 9 --runs runs/sweep_seeds --out docs/sweep_seeds",
                    sweep_table("continual")),
    "sweep_long": (
        ("docs/sweep_long/sweep_cost.csv", "docs/sweep_levers/sweep_cost.csv",
         "docs/sweep_cost.csv"),
        "python scripts/sweep_cost.py --jobs 2 --lambdas 0 10 25 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_long --out docs/sweep_long --inner-init "
        "runs/sweep_levers/inner_init/ckpt.pt -- trainer.lanes=8 sac.utd_ratio=0.25 "
        "ppo.init_log_std=-1.0 trainer.outer_iterations=80; its 40-iteration column by "
        "python scripts/sweep_cost.py --jobs 2 --lambdas 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_levers --out docs/sweep_levers -- trainer.lanes=8 "
        "sac.utd_ratio=0.25 ppo.init_log_std=-1.0; its last by " + SWEEP, sweep_long_table),
    "sweep_grid": (
        ("docs/sweep_grid/ent0.001/sweep_cost.csv", "docs/sweep_grid/ent0.01/sweep_cost.csv",
         "docs/sweep_grid/ent0.03/sweep_cost.csv", "docs/sweep_grid/lr1e-3/sweep_cost.csv",
         "docs/sweep_long/sweep_cost.csv"), GRID,
        settings_at(100.0, "grid head, ppo.entropy_coeff 0.001 (the default's)",
                    "grid head, ppo.entropy_coeff 0.01", "grid head, ppo.entropy_coeff 0.03",
                    "grid head, ppo.lr 1e-3 (the default's 3e-3), entropy 0.001",
                    "TanhNormal head, log std -1.0 (the table above)")),
}
