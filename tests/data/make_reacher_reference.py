"""Writes tests/data/reacher_reference.json: seeded Reacher runs' numbers, the reference that
tests/test_reacher_reference.py holds later code to (the Reacher flagship's numbers must not
change when the upper level grows beyond 2-D targets). Written with the 2-D-only code of
commit 120fdce; rerun only for a deliberate change of the numbers, and say why in the commit.

    python tests/data/make_reacher_reference.py
"""

import json
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)

from bilevel_torchrl.config import compose  # noqa: E402
from bilevel_torchrl.factory import make_trainer  # noqa: E402

#: name -> overrides of configs/smoke.yaml (as the reference ran them: upper.start_target is the
#: former name of upper.start_config, still read)
RUNS = {
    "sac_ppo": ["trainer.outer_iterations=2"],
    "analytic_ppo_uniform": ["inner.kind=analytic", "trainer.outer_iterations=4", "upper.horizon=3",
                             "upper.reset_mode=uniform", "trainer.oracle_grid=0",
                             "upper.features=[time,return]", "reacher.config_noise=0.01",
                             "upper.lambda_cost=0.5"],
    "tabular_grid_oracle": ["inner.kind=tabular", "trainer.configurator=grid_oracle",
                            "trainer.oracle_grid=5", "upper.max_shift=0.125", "upper.lambda_cost=0.1",
                            "upper.start_target=[-0.25,-0.25]", "upper.horizon=3"],
    "analytic_random_adversarial": ["inner.kind=analytic", "trainer.configurator=random",
                                    "upper.objective=adversarial", "trainer.oracle_grid=0"],
}
KEYS = ("episode_return", "J_mean", "J_final", "cost_mean", "oracle_W_star", "oracle_W_fixed",
        "oracle_W_star_fresh", "normalized_score", "ppo/loss_objective", "ppo/loss_critic")


def run(overrides: list[str]) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        raw = compose("smoke", overrides + [f"run_dir={tmp}", "trainer.tensorboard=false",
                                            "trainer.figure_every=0"])
        from bilevel_torchrl.config import load_config

        trainer = make_trainer(load_config(raw))
        try:
            hist = trainer.run()
        finally:
            trainer.close()
    return [{k: h[k] for k in KEYS if k in h} for h in hist]


def main() -> None:
    out = {name: {"overrides": ov, "history": run(ov)} for name, ov in RUNS.items()}
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "reacher_reference.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
