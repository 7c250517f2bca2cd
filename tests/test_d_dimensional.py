"""d-dimensional configuration boxes: the box's step and cost, the grid oracle against brute
force in 3-D, the sampling oracle against a known optimum in 4-D, and the nested trainer with
PPO and the baselines on boxes other than Reacher's."""

import itertools
import math

import _script  # tests/_script.py: scripts as forked processes
import numpy as np
import pytest
import torch

from bilevel_torchrl.box import GRID_ORACLE_MAX_DIM, ConfigBox
from bilevel_torchrl.config import ConfigError, load_config
from bilevel_torchrl.envs.standins import AnalyticLane
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.lower import PerLane
from bilevel_torchrl.outer import GridOracle, PPOConfigurator, SamplingOracle
from bilevel_torchrl.outer.config import PPOConfig
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
from bilevel_torchrl.upper import UpperConfig


# ------------------------------------------------------------------------- the box
def test_box_step_clips_each_dimension_to_its_own_bounds_and_shift():
    box = ConfigBox([1.5, 0.3, -1.0], [7.5, 2.0, 1.0], [1.0, 0.25, 0.5], weights=[0.5, 2.0, 1.0])
    theta = torch.tensor([[7.0, 0.4, 0.9]], dtype=torch.float64)
    req, applied = box.step(theta, torch.tensor([[3.0, -1.0, 0.05]], dtype=torch.float64))
    assert applied.tolist() == [[1.0, -0.25, 0.05]]  # each shift clipped to its max_shift
    assert req[0].tolist() == pytest.approx([7.5, 0.3, 0.95])  # then the box, per dimension
    cost = box.cost(applied, 2.0)
    assert float(cost) == pytest.approx(2.0 * math.sqrt(0.5 ** 2 + 0.5 ** 2 + 0.05 ** 2))
    # the configurator's view: [-1, 1] per dimension
    assert box.normalize(torch.tensor([[1.5, 2.0, 0.0]])).tolist() == [[-1.0, 1.0, 0.0]]
    u = box.uniform(1000, torch.Generator().manual_seed(0))
    assert bool((u >= box.low.float()).all() and (u <= box.high.float()).all())
    assert box.grid_sizes() == (7, 8, 5)  # spacing = max_shift per axis
    g = box.grid((2, 3, 2))
    assert g.shape == (12, 3) and g[0].tolist() == [1.5, 0.3, -1.0] and g[-1].tolist() == [7.5, 2.0, 1.0]
    assert box.shift_grid(3).shape == (27, 3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(low=[0.0, 1.0], high=[1.0, 1.0], max_shift=0.1), "low < high in dimension 1"),
    (dict(low=[0.0, 0.0], high=[1.0], max_shift=0.1), r"upper.high: must have 2 entries"),
    (dict(low=[0.0], high=[1.0], max_shift=[0.1, 0.2]), r"upper.max_shift: must have 1 entries"),
    (dict(low=[0.0], high=[1.0], max_shift=-0.1), r"upper.max_shift\[0\]: must be > 0"),
    (dict(low=[0.0], high=[1.0], max_shift=0.1, weights=[-1.0]), r"upper.cost_weights\[0\]"),
])
def test_box_errors_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ConfigBox(**kwargs)


def test_upper_config_box_fields_are_checked_together_and_name_the_field():
    ok = UpperConfig(low=(1.5, 0.3, 0.0), high=(7.5, 2.0, 1.0), max_shift=(1.0, 0.25, 0.1),
                            start_config=(3.0, 1.0, 0.5), cost_weights=(0.2, 1.0, 1.0))
    assert ok.max_shift == (1.0, 0.25, 0.1) and ok.start_config == (3.0, 1.0, 0.5)
    base = {"inner": {"kind": "analytic"},
            "upper": {"low": [1.5, 0.3], "high": [7.5, 2.0], "max_shift": [1.0, 0.25],
                      "start_config": [9.0, 1.0], "cost_weights": [1.0, 1.0, 1.0]}}
    with pytest.raises(ConfigError) as e:
        load_config(base)
    text = str(e.value)
    assert "upper.start_config[0]: must be <= 7.5, got 9.0" in text
    assert "upper.cost_weights" in text and "must have 2 entries" in text
    assert len(e.value.errors) == 2  # exactly the two bad fields, nothing about low/high
    with pytest.raises(ConfigError, match=r"\n  - upper.high\[0\]: must be > low\[0\] = 1.0, got 0.5"):
        load_config({"upper": {"low": [1.0], "high": [0.5], "start_config": [0.7]}})
    with pytest.raises(ConfigError, match="needs env.space .* or inner.kind=analytic"):
        load_config({"upper": {"low": [0.0, 0.0], "high": [1.0, 1.0], "start_config": [0.5, 0.5]}})


def test_reacher_box_keeps_the_float_arithmetic():
    box = ConfigBox.symmetric(0.25, 0.05)
    assert box.bounds == 0.25 and box.max_shift == 0.05 and box.names == ("x", "y")
    t = torch.tensor([[0.24, -0.1]])
    a = torch.tensor([[0.07, -0.01]])
    req, applied = box.step(t, a)
    assert torch.equal(req, (t + a.clamp(-0.05, 0.05)).clamp(-0.25, 0.25))
    assert torch.equal(box.normalize(t), t / 0.25)


# ----------------------------------------------------------- grid oracle, brute force
def _brute_force(points, shifts, box, J, lam, K, lam_c, start):
    """Every shift sequence from grid point ``start``: the best K-step discounted return,
    stepping with NumPy (clip the shift, then the box; snap per axis on the product grid).
    Each (point, shift) step is computed once, then every sequence is walked through them."""
    P = points.numpy()
    axes = [np.unique(P[:, i]) for i in range(P.shape[1])]
    index = {tuple(p): i for i, p in enumerate(np.round(P, 12))}
    lo, hi, ms = box.low.numpy(), box.high.numpy(), box.max_shift_vec.numpy()
    w = np.ones(P.shape[1]) if box.weights is None else box.weights.numpy()

    def step(i, b):
        s = np.clip(shifts[b].numpy(), -ms, ms)
        q = np.clip(P[i] + s, lo, hi)
        p = np.array([ax[np.abs(ax - x).argmin()] for ax, x in zip(axes, q, strict=True)])
        j = index[tuple(np.round(p, 12))]
        return j, float(J[j]) - lam_c * float(np.linalg.norm(w * s))

    table = {(i, b): step(i, b) for i in range(len(P)) for b in range(len(shifts))}
    stay = {b for b in range(len(shifts)) if np.allclose(shifts[b].numpy(), 0)}
    best, fixed = -math.inf, None
    for seq in itertools.product(range(len(shifts)), repeat=K):
        i, ret = start, 0.0
        for k, b in enumerate(seq):
            i, r = table[i, b]
            ret += lam ** k * r
        best = max(best, ret)
        if stay.issuperset(seq):
            fixed = ret
    return best, fixed


def test_three_dimensional_grid_oracle_matches_brute_force_on_an_analytic_oracle():
    box = ConfigBox([0.0, -1.0, 1.0], [1.0, 1.0, 2.0], [0.5, 1.0, 0.5], weights=[1.0, 0.5, 2.0])
    sizes = box.grid_sizes()
    assert sizes == (3, 3, 3)
    points, shifts = box.grid(sizes), box.shift_grid(3)
    centre = torch.tensor([0.9, -0.6, 1.4], dtype=torch.float64)
    oracle = AnalyticLane(box=box, j_fn=lambda t: -float(torch.linalg.vector_norm(t - centre)))
    J = oracle.evaluate_at(points)
    K, lam, lam_c = 3, 0.9, 0.3
    g = GridOracle(points, shifts, None, None, lam_c, lam, K, box=box)
    g.refresh(J)
    for start in (0, 13, 26):  # a corner, the center, the opposite corner
        best, fixed = _brute_force(points, shifts, box, J, lam, K, lam_c, start)
        assert float(g.W_star[start]) == pytest.approx(best, abs=1e-9)
        assert float(g.W_fixed[start]) == pytest.approx(fixed, abs=1e-9)
    # the greedy policy's path from the corner reaches the value it promises
    assert float(g.policy_values(J)[0]) == pytest.approx(float(g.W_star[0]), abs=1e-9)


# ----------------------------------------------------------------- sampling oracle
def test_sampling_oracle_finds_the_known_optimum_in_four_dimensions():
    """With no cost and J = -||theta - c||, moving each coordinate towards c as fast as the
    shift bound allows is optimal at every step (the reachable set after k steps is a box
    around the start), so the optimum is known in closed form."""
    d, K, lam = 4, 4, 0.9
    box = ConfigBox([-1.0] * d, [1.0] * d, [0.2, 0.1, 0.3, 0.15])
    c = torch.tensor([0.7, -0.5, 0.2, -0.9], dtype=torch.float64)
    start = torch.zeros(1, d, dtype=torch.float64)

    def J_fn(pts):
        return -torch.linalg.vector_norm(torch.as_tensor(pts, dtype=torch.float64) - c, dim=-1)

    opt, fixed = 0.0, 0.0
    for k in range(K):
        reach = box.max_shift_vec * (k + 1)
        best = torch.maximum(torch.minimum(c, start[0] + reach), start[0] - reach)
        opt += lam ** k * float(J_fn(best[None])[0])
        fixed += lam ** k * float(J_fn(start)[0])
    so = SamplingOracle(box, 0.0, lam, K, starts=start)  # 20 rounds of 128 plans, 16 elites
    w = float(so.solve(J_fn)[0])
    assert float(so.W_fixed[0]) == pytest.approx(fixed)
    assert w <= opt + 1e-9  # a reference, not above the optimum
    assert (w - fixed) / (opt - fixed) > 0.97
    assert float(so.plan_values(J_fn)[0]) == pytest.approx(w)  # exact J: no bias
    assert so.evaluations == 20 * 128 * K + K


# ------------------------------------------------------------------ the trainer
class Lanes(PerLane):
    def __init__(self, box, n, j_fn):
        super().__init__([AnalyticLane(box=box, j_fn=j_fn, seed=i) for i in range(n)])


def _trainer(d, configurator, box, j_fn, **up):
    tr = TrainerConfig(outer_iterations=2, lanes=2, configurator=configurator, progress=False,
                       tensorboard=False, figure_every=0)
    cfg = UpperConfig(low=tuple(box.low.tolist()), high=tuple(box.high.tolist()),
                             max_shift=tuple(box.max_shift_vec.tolist()), horizon=3,
                             phase_frames=0, start_config=tuple([0.0] * d), **up)
    lanes = Lanes(box, 2, j_fn)
    conf = None
    if configurator == "ppo":
        conf = PPOConfigurator(d + len(cfg.features), box.max_shift, PPOConfig(epochs=1, minibatch_size=2),
                               act_dim=d)
    elif configurator == "fixed":
        from bilevel_torchrl.outer import FixedConfigurator

        conf = FixedConfigurator()
    elif configurator == "random":
        from bilevel_torchrl.outer import RandomConfigurator

        conf = RandomConfigurator(box.max_shift, seed=0)
    return NestedTrainer(tr, cfg, lanes, conf, box=box)


@pytest.mark.parametrize("configurator", ["ppo", "fixed", "random", "grid_oracle"])
def test_trainer_runs_a_three_dimensional_box_with_every_configurator(configurator):
    d = 3
    box = ConfigBox([-1.0] * d, [1.0] * d, 0.5, names=("mass", "friction", "gear"))
    c = torch.tensor([0.5, -0.5, 1.0], dtype=torch.float64)
    tr = _trainer(d, configurator, box, lambda t: -float(torch.linalg.vector_norm(t - c)),
                  features=("time",), lambda_cost=0.1)
    assert tr.oracle_kind == "grid" and tr.oracle.points.shape == (125, 3)
    hist = tr.run()
    assert len(hist) == 2
    last = hist[-1]
    assert set(f"config_final/{n}" for n in box.names) <= set(last)
    assert tr.last_batch["action"].shape == (2, 3, 3)  # lanes, K, d
    assert bool((tr.last_batch["next", "target"].abs() <= 1.0 + 1e-6).all())
    if configurator == "fixed":
        assert last["normalized_score"] == pytest.approx(0.0, abs=1e-6)
    if configurator == "grid_oracle":  # exact J, no noise: it earns its own W*
        assert last["episode_return"] == pytest.approx(last["oracle_W_star"], abs=1e-5)
        assert last["normalized_score"] == pytest.approx(1.0, abs=1e-5)
    if configurator == "ppo":
        assert "ppo/loss_objective" in last


def test_trainer_uses_the_sampling_oracle_above_three_dimensions():
    d = GRID_ORACLE_MAX_DIM + 2
    box = ConfigBox([-1.0] * d, [1.0] * d, 0.25)
    c = torch.linspace(-0.6, 0.6, d, dtype=torch.float64)
    tr = _trainer(d, "grid_oracle", box, lambda t: -float(torch.linalg.vector_norm(t - c)),
                  lambda_cost=0.05)
    assert tr.oracle_kind == "sampling" and isinstance(tr.oracle, SamplingOracle)
    hist = tr.run()
    last = hist[-1]
    assert last["oracle_W_star"] > last["oracle_W_fixed"] and last["oracle_evaluations"] > 0
    # the configurator plays the plan it found: with exact J it earns that plan's value
    assert last["episode_return"] == pytest.approx(last["oracle_W_star"], abs=1e-4)


def test_config_route_builds_a_box_run_with_ppo():
    cfg = load_config({
        "inner": {"kind": "analytic"}, "run_dir": "never-written",
        "upper": {"low": [1.5, 0.3, 0.0], "high": [7.5, 2.0, 1.0], "max_shift": [1.0, 0.25, 0.2],
                  "start_config": [3.5, 1.0, 0.5], "horizon": 2, "phase_frames": 0,
                  "cost_weights": [0.2, 1.0, 1.0]},
        "trainer": {"outer_iterations": 1, "lanes": 2, "progress": False, "tensorboard": False,
                    "figure_every": 0},
        "ppo": {"epochs": 1, "minibatch_size": 2}})
    tr = make_trainer(cfg, write=False)
    assert tr.box.dim == 3 and tr.configurator.act_dim == 3
    hist = tr.run()
    assert tr.last_batch["next", "target"].shape == (2, 2, 3)
    # the cost is the weighted one: lambda_cost * ||w * shift||
    sh = tr.last_batch["next", "shift"]
    want = cfg.upper.lambda_cost * torch.linalg.vector_norm(sh * torch.tensor([0.2, 1.0, 1.0]), dim=-1)
    assert torch.allclose(tr.last_batch["next", "cost"].squeeze(-1), want, atol=1e-5)
    assert math.isfinite(hist[-1]["oracle_W_star"])


def test_configurator_env_is_a_torchrl_env_over_a_three_dimensional_box():
    from torchrl.envs.utils import check_env_specs

    from bilevel_torchrl.trainer import ConfiguratorEnv

    cfg = UpperConfig(low=(1.5, 0.3, 0.0), high=(7.5, 2.0, 1.0), max_shift=(1.0, 0.25, 0.1),
                             horizon=3, phase_frames=0, lambda_cost=0.5, cost_weights=(0.2, 1.0, 1.0),
                             features=("time",))
    box = ConfigBox(cfg.low, cfg.high, cfg.max_shift, cfg.cost_weights)
    env = ConfiguratorEnv(cfg, AnalyticLane(box=box), seed=0)
    check_env_specs(env)
    assert env.action_spec.shape == (3,) and env.observation_spec["observation"].shape == (4,)
    td = env.reset()
    assert td["target"].tolist() == pytest.approx([4.5, 1.15, 0.5])  # null start: the center
    td["action"] = torch.tensor([2.0, -0.1, 0.05])
    out = env.step(td)["next"]
    assert out["target"].tolist() == pytest.approx([5.5, 1.05, 0.55])
    want = 0.5 * math.sqrt((0.2 * 1.0) ** 2 + 0.1 ** 2 + 0.05 ** 2)
    assert float(out["cost"]) == pytest.approx(want, rel=1e-5)
    assert float(out["reward"]) == pytest.approx(float(out["inner_return"]) - want, rel=1e-5)
    with pytest.raises(ValueError, match="must be a finite shift of 3 entries"):
        td["action"] = torch.tensor([float("nan"), 0.0, 0.0])
        env.step(td)


def test_scripts_train_evaluate_and_compare_a_three_dimensional_box(tmp_path):
    """train_bilevel.py, evaluate.py and compare.py on a 3-D box from the command line."""
    import csv
    import json
    import os
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    box = ["inner.kind=analytic", "upper.low=[1.5,0.3,0.0]", "upper.high=[7.5,2.0,1.0]",
           "upper.max_shift=[1.5,0.425,0.25]", "upper.start_config=[3.0,0.725,0.5]",
           "upper.lambda_cost=0.1", "upper.phase_frames=0", "upper.horizon=2"]

    def script(name, *args):
        r = _script.run([sys.executable, os.path.join(root, "scripts", name), *args],
                           capture_output=True, text=True, cwd=root, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        return r

    run = tmp_path / "run"
    # the start is a grid point, so that the grid oracle plays the path it solved for
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", *box,
           "trainer.oracle_grid=0")
    out = json.loads(script("evaluate.py", str(run), "--json", "--no-plot").stdout)
    assert out["names"] == ["theta0", "theta1", "theta2"] and out["grid_sizes"] == [5, 5, 5]
    assert len(out["grid"]) == 125 and len(out["path"][0]["targets"][0]) == 3
    assert out["grid_oracle_moves"]
    # the analytic J of a box: minus the distance to its center in half-widths
    for p in out["grid"][:10]:
        z = [(p["theta0"] - 4.5) / 3.0, (p["theta1"] - 1.15) / 0.85, (p["theta2"] - 0.5) / 0.5]
        assert p["J"] == pytest.approx(-math.sqrt(sum(x * x for x in z)), abs=1e-6)
    script("compare.py", "--config-name", "smoke", "--seeds", "0", "--methods", "fixed", "grid_oracle",
           "--out", str(tmp_path), "--runs", str(tmp_path / "runs"), "--", *box,
           "trainer.oracle_grid=0")
    scores = list(csv.DictReader((tmp_path / "comparison_scores.csv").open()))
    assert float(scores[0]["grid_oracle_S"]) == pytest.approx(1.0, abs=1e-5)
    assert float(scores[0]["fixed_S"]) == pytest.approx(0.0, abs=1e-5)
