"""Seed 001's Table 2 config, the iteration form (updates per batch, lam per iteration),
and the experiment helpers (resumable runs, percentiles)."""

import csv
import json
import sys
from pathlib import Path

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch

from bilevel_torchrl.config import compose
from bilevel_torchrl.envs import InnerEnvConfig
from bilevel_torchrl.experiments.curves import percentile_rows, read_curve, run_curve
from bilevel_torchrl.inner import HuRLConfig, SACConfig, lam_schedule, sac_for_reacher, sac_from_env_config

ROOT = Path(__file__).resolve().parents[1]


def _faithful():
    cfg = compose("hurl_sparse_reacher")
    return cfg, SACConfig.from_dict(cfg["sac"]), InnerEnvConfig.from_dict(cfg["env"])


def test_faithful_config_equals_table_2_field_by_field():
    cfg, sac, env = _faithful()
    table2 = {  # seed 001, Table 2 (Sparse-Reacher-v2)
        "evaluation horizon": (env.max_episode_steps, 500),
        "gamma": (sac.gamma, 0.9),
        "batch size (frames per iteration)": (sac.frames_per_batch, 10000),
        "policy NN": (sac.actor_hidden, (64, 64)),
        "value NN": (sac.critic_hidden, (256, 256)),
        "activation": (sac.activation, "tanh"),
        "policy step size": (sac.actor_lr, 2.5e-4),
        "value step size": (sac.critic_lr, 2.5e-4),
        "target step size": (sac.tau, 0.02),
        "minibatch size": (sac.batch_size, 128),
        "grad steps per iteration": (sac.updates_per_batch, 1024),
        "HuRL lam0": (sac.hurl.lam0, 0.5),
        "HuRL alpha": (sac.hurl.alpha, 1e5),
    }
    for name, (got, want) in table2.items():
        assert got == want, f"{name}: {got!r} != Table 2's {want!r}"
    # The sparse goal of radius 0.01 and h = r - 100 ||e - g||.
    assert env.id is None and env.sparse and env.success_radius == 0.01
    assert sac.hurl.enabled and sac.hurl.heuristic == "distance"
    assert sac.hurl.distance_scale == 100.0
    # lam moves once per iteration and stays at lam0 over the whole budget (alpha = 1e5).
    assert sac.hurl.iter_frames == sac.frames_per_batch
    n_iters = cfg["train"]["total_frames"] // sac.frames_per_batch
    assert sac.hurl.num_iters == n_iters
    lam_end = lam_schedule(n_iters, kind=sac.hurl.schedule, lam0=0.5, alpha=1e5,
                           num_iters=n_iters)
    assert 0.5 <= lam_end < 0.5 + 1e-4
    # The seed's evaluation: 10 rollouts of the mean policy after every iteration.
    assert cfg["train"]["eval_episodes"] == 10 and sac.eval_episodes == 10
    assert cfg["train"]["eval_every"] == sac.frames_per_batch
    # Garage's SAC: the first iteration is collected by the initial policy.
    assert sac.init_random_frames == 0


def test_faithful_learner_has_the_table_2_nets_and_episodes():
    _, sac, env = _faithful()
    L = sac_from_env_config(sac, env)
    try:
        assert L.max_episode_steps == 500 and L.obs_dim == 10 and L.act_dim == 2
        widths = [m.out_features for m in L.actor_net.modules()
                  if isinstance(m, torch.nn.Linear)]
        assert widths == [64, 64, 4]  # (64, 64), then loc and scale of 2 actions
        assert any(isinstance(m, torch.nn.Tanh) for m in L.actor_net.modules())
        assert [w.shape[1] for w in L.backend.critic.weights[:2]] == [256, 256]
        # The 20 sub-envs each run one whole 500-step episode per 10 000-frame batch.
        assert sac.frames_per_batch == sac.num_envs * L.max_episode_steps
    finally:
        L.close()


def test_updates_per_batch_replaces_the_ratio_and_lam_is_that_of_the_batchs_iteration():
    hurl = HuRLConfig(enabled=True, heuristic="distance", lam0=0.2, schedule="linear",
                      alpha=1.0, num_iters=3, iter_frames=100)
    cfg = SACConfig(actor_hidden=(16,), critic_hidden=(16,), batch_size=16,
                    init_random_frames=100, frames_per_batch=100, updates_per_batch=7,
                    utd_ratio=5.0, eval_episodes=1, hurl=hurl)
    L = sac_for_reacher(cfg)
    try:
        m = L.train(100)
        assert (m["updates"], m["frames"]) == (7, 100)
        assert L.lam == pytest.approx(0.2)  # the updates after batch 1 used lam_1
        L.train(200)
        assert L.updates == 21
        assert L.lam == pytest.approx(1.0)  # batch 3 began at 200 frames: lam_3 = 1
    finally:
        L.close()
    with pytest.raises(ValueError, match=r"updates_per_batch: must be >= 0, got -1"):
        SACConfig(updates_per_batch=-1)


def test_one_short_faithful_iteration_logs_frames_updates_return_and_success(tmp_path):
    run = tmp_path / "faithful"
    # The Table 2 config, one iteration made short: 1000 frames (two 500-step episodes of
    # two sub-envs) and 32 updates, evaluated on 2 rollouts.
    proc = _script.run(
        [sys.executable, "scripts/train_sac.py", "--config-name", "hurl_sparse_reacher",
         f"run_dir={run}", "train.progress=false", "train.total_frames=1000",
         "train.eval_every=1000", "train.log_every=1000", "train.checkpoint_every=1000",
         "train.eval_episodes=2", "sac.num_envs=2", "sac.frames_per_batch=1000",
         "sac.updates_per_batch=32", "sac.hurl.iter_frames=1000"],
        cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [json.loads(x) for x in (run / "evals.jsonl").read_text().splitlines()]
    assert len(lines) == 1
    ev = lines[0]
    assert (ev["frames"], ev["updates"], ev["episodes"], ev["length"]) == (1000, 32, 2, 500)
    # The sparse reward is 0 or -1 per step: each 500-step return is an integer, so the
    # mean of two is a multiple of 0.5 (the dense reward's return is not); an agent of 1000
    # frames stays out of the 0.01 m success radius for nearly every step, and the success
    # rate of two episodes is 0, 0.5 or 1.
    assert ev["return"] * 2 == round(ev["return"] * 2), ev
    assert -500.0 <= ev["return"] < -450.0, ev
    assert ev["success_rate"] in (0.0, 0.5, 1.0), ev
    assert ev["lam"] == pytest.approx(0.5)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/updates", "eval/return", "eval/success_rate", "train/lam"} <= tags
    assert [e.value for e in acc.Scalars("train/updates")] == [32]
    assert [e.step for e in acc.Scalars("eval/return")] == [1000]


def _tiny(seed=0, **hurl):
    sac = SACConfig(seed=seed, actor_hidden=(16,), critic_hidden=(16,), batch_size=16,
                    init_random_frames=0, frames_per_batch=100, updates_per_batch=4,
                    num_envs=2, eval_episodes=2,
                    hurl=HuRLConfig(**hurl) if hurl else HuRLConfig()).to_dict()
    return sac, {"id": None, "sparse": True, "max_episode_steps": 50}


def test_run_curve_evaluates_every_iteration_resumes_skips_and_extends(tmp_path):
    sac, env = _tiny()
    d = str(tmp_path / "run")
    c = run_curve(d, sac, env, iterations=2, eval_episodes=2, eval_before=True,
                  checkpoint_every=1)
    assert [r["iteration"] for r in c["records"]] == [0, 1, 2]
    assert [(r["frames"], r["updates"]) for r in c["records"]] == [(0, 0), (100, 4), (200, 8)]
    assert c["finished_iterations"] == 2 and all("success_rate" in r for r in c["records"])
    mtime = (tmp_path / "run" / "curve.json").stat().st_mtime_ns
    assert run_curve(d, sac, env, iterations=2)["records"] == c["records"]  # skipped
    assert (tmp_path / "run" / "curve.json").stat().st_mtime_ns == mtime
    c3 = run_curve(d, sac, env, iterations=3, eval_episodes=2)  # extended from the checkpoint
    assert [r["iteration"] for r in c3["records"]] == [0, 1, 2, 3]
    assert c3["records"][:3] == c["records"] and c3["records"][3]["updates"] == 12
    # A run killed after its checkpoint at iteration 3 but with a curve that went further
    # redoes what followed the checkpoint.
    curve = read_curve(d)
    curve["records"].append({**curve["records"][-1], "iteration": 4})
    curve["finished_iterations"] = -1
    (tmp_path / "run" / "curve.json").write_text(json.dumps(curve))
    c4 = run_curve(d, sac, env, iterations=4, eval_episodes=2)
    assert [r["iteration"] for r in c4["records"]] == [0, 1, 2, 3, 4]
    assert c4["records"][4]["frames"] == 400


def test_percentile_rows_are_over_seeds_per_iteration_and_keep_common_iterations():
    def curve(values, start=1):
        return {"records": [{"iteration": i, "frames": 10 * i, "return": v,
                             "success_rate": v / 10}
                            for i, v in enumerate(values, start)]}

    curves = {"a": [curve([1, 2, 3]), curve([3, 4]), curve([5, 6])],
              "bc": [{"records": [{"iteration": 0, "frames": 0, "return": 7.0}]}]}
    rows = percentile_rows(curves, flat=("bc",))
    a = [r for r in rows if r["method"] == "a"]
    assert [r["iteration"] for r in a] == [1, 2]  # iteration 3 is one seed's only
    assert (a[0]["return_p25"], a[0]["return_p50"], a[0]["return_p75"]) == (2.0, 3.0, 4.0)
    assert a[1]["success_rate_p50"] == pytest.approx(0.4) and a[1]["seeds"] == 3
    bc = [r for r in rows if r["method"] == "bc"]
    assert [r["iteration"] for r in bc] == [0, 1, 2, 3]
    assert all(r["return_p50"] == 7.0 and "success_rate_p50" not in r for r in bc)


def test_sparse_experiment_script_runs_its_seeds_and_writes_figure_and_csv(tmp_path):
    out = tmp_path / "fig"
    args = [sys.executable, "scripts/hurl_sparse_experiment.py", "--run-dir",
            str(tmp_path / "runs"), "--out", str(out), "--seeds", "1", "--iterations", "1",
            "--override", "sac.frames_per_batch=200", "sac.updates_per_batch=4",
            "sac.num_envs=4", "env.max_episode_steps=50", "sac.actor_hidden=[16]",
            "sac.critic_hidden=[16]", "train.eval_episodes=2"]  # in one process: the runner's
    # local processes are tests/test_runner.py's; a fork of this one (tests/_script.py)
    proc = _script.run(args, cwd=ROOT, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 runs (2 methods x 1 seeds) of 1 iterations x 200 frames" in proc.stdout
    rows = (tmp_path / "fig.csv").read_text().splitlines()
    assert rows[0].startswith("method,iteration,frames,seeds,return_p25,return_p50")
    assert {r.split(",")[0] for r in rows[1:]} == {"sac", "hurl"}
    assert all(r.split(",")[3] == "1" for r in rows[1:])
    assert (tmp_path / "fig.png").stat().st_size > 1000
    # each run's last iteration, and their summary against SAC
    runs = list(csv.DictReader((tmp_path / "fig_runs.csv").open()))
    assert {(r["method"], r["seed"]) for r in runs} == {("sac", "0"), ("hurl", "0")}
    summary = list(csv.DictReader((tmp_path / "fig_summary.csv").open()))
    assert {(r["metric"], r["method"], r["n"]) for r in summary} == {
        (m, k, "1") for m in ("return", "success_rate") for k in ("sac", "hurl")}
    (ret,) = [r for r in runs if r["method"] == "hurl"]
    assert float(next(r["iqm"] for r in summary if r["metric"] == "return"
                      and r["method"] == "hurl")) == pytest.approx(float(ret["return"]))
    summary = json.loads((tmp_path / "runs" / "summary.json").read_text())
    assert summary["iterations"] == 1 and set(summary["final"]) == {"sac", "hurl"}
    walls = {m: read_curve(str(tmp_path / "runs" / m / "seed0"))["wall_s"] for m in ("sac", "hurl")}
    assert summary["run_wall_s"] == pytest.approx(walls)
    for m in ("sac", "hurl"):
        c = read_curve(str(tmp_path / "runs" / m / "seed0"))
        assert c["meta"] == {"method": m, "seed": 0} and c["sac"]["seed"] == 0
        assert c["sac"]["hurl"]["enabled"] == (m == "hurl")
    # everything finished: nothing is started, so the rerun can be a fork of this process
    proc = _script.run(args, cwd=ROOT, timeout=120)
    assert proc.returncode == 0 and "2 runs: 2 done before, 0 to run" in proc.stdout, \
        proc.stderr[-2000:]


def test_dense_config_and_methods_follow_table_3_hopper():
    import importlib.util

    spec = importlib.util.spec_from_file_location("pipeline", ROOT / "scripts" /
                                                  "hurl_dense_pipeline.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cfg = compose("hurl_dense_hopper")
    sac = SACConfig.from_dict(cfg["sac"])
    assert cfg["env"]["id"] == "Hopper-v5" and InnerEnvConfig.from_dict(cfg["env"])
    got = (sac.gamma, sac.frames_per_batch, sac.actor_hidden, sac.critic_hidden,
           sac.activation, sac.actor_lr, sac.critic_lr, sac.tau, sac.batch_size,
           sac.updates_per_batch, sac.hurl.mc_hidden, sac.hurl.mc_lr, sac.hurl.mc_batch_size,
           sac.hurl.mc_epochs)
    assert got == (0.999, 4000, (64, 64), (256, 256), "tanh", 2.5e-4, 5e-4, 0.02, 128, 1024,
                   (256, 256), 1e-3, 128, 30)
    jobs = {m: mod.method_job(cfg, "/r", m, 3, 7, "/d.pt") for m in mod.METHODS}
    for m, j in jobs.items():
        s = SACConfig.from_dict(j["sac"])
        assert s.seed == 3 and j["eval_before"]
        assert j["bc_path"] == (None if m == "sac" else "/d.pt")
        assert j["iterations"] == (0 if m == "bc" else 7)
    hz, hm = (SACConfig.from_dict(jobs[m]["sac"]).hurl for m in ("hurl_zero", "hurl_mc"))
    assert (hz.enabled, hz.heuristic, hz.lam0, hz.alpha, hz.schedule) == \
        (True, "zero", 0.98, 1e-5, "tanh")
    assert (hm.enabled, hm.heuristic, hm.lam0, hm.alpha, hm.schedule, hm.mc_path) == \
        (True, "mc", 0.95, 1e5, "tanh", "/d.pt")
    assert not any(SACConfig.from_dict(jobs[m]["sac"]).hurl.enabled
                   for m in ("bc", "sac", "sac_bc"))


def test_final_table_prints_the_medians_and_quartiles_it_has():
    from bilevel_torchrl.experiments.curves import final_table

    final = {"SAC": {"seeds": 10, "iteration": 50, "frames": 500000, "success_rate_p50": 0.0,
                     "success_rate_p25": 0.0, "success_rate_p75": 0.1, "return_p50": -500.0,
                     "return_p25": -500.0, "return_p75": -499.8}}
    lines = final_table(final, ("success_rate", "return")).splitlines()
    assert lines[0] == ("| method | seeds | iteration | frames | success p50 [p25, p75] | "
                        "return p50 [p25, p75] |")
    assert lines[2] == "| SAC | 10 | 50 | 500000 | 0.00 [0.00, 0.10] | -500.0 [-500.0, -499.8] |"
    # a metric no method has (no success rate on Hopper) is left out
    hop = {"BC": {"seeds": 5, "iteration": 0, "frames": 0, "return_p50": 1.0, "return_p25": 0.5,
                  "return_p75": 2.0}}
    row = final_table(hop, ("success_rate", "return")).splitlines()[2]
    assert row == "| BC | 5 | 0 | 0 | 1.0 [0.5, 2.0] |"
