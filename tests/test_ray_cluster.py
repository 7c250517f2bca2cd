"""A multi-node run on Ray's simulated cluster (``ray.cluster_utils.Cluster``): a head with no
CPUs and two one-CPU nodes, joined through ``ray.address``. Each lane group's actor lands on
its own node, and the run gives the serial executor's numbers; a grid of runs placed on it by
the experiment runner gives the CSVs of the same grid run in one process; a user's plugin reaches
the actors on the nodes (they check the config too, so without the plugin, imported there from
the folder the driver found it in, they would not know its configurator's name), and the run it
made resumes serially."""

import os

import ray
from ray.cluster_utils import Cluster
from test_example import SMALL

import bilevel_torchrl
from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.factory import make_trainer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PENDULUM = [os.path.join(ROOT, "examples", "pendulum", "configs")]
QUICK = ["trainer.oracle_every=0", "trainer.final_evaluation=false"]  # the groups' work only
OVER = ["trainer.progress=false", "trainer.figure_every=0", "inner.lane_groups=2",
        "trainer.outer_iterations=2"]


def run(over):
    tr = make_trainer(load_config(compose("smoke", OVER + over)))
    try:
        return tr, tr.run(), getattr(tr.executor, "placement", None)
    finally:
        tr.close()


def test_groups_and_grids_spread_over_the_nodes_of_a_cluster_and_match_serial(tmp_path,
                                                                              serial_grid):
    # one cluster for both: a run's lane groups, then a grid of runs (the experiment runner)
    from test_runner import grid_csv

    _, h_serial, _ = run([f"run_dir={tmp_path / 'serial'}"])
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [cluster.add_node(num_cpus=1, object_store_memory=200 * 2**20) for _ in range(2)]
    try:
        tr, h_ray, placement = run([f"run_dir={tmp_path / 'ray'}", "executor=ray",
                                    f"ray.address={cluster.address}"])
        on, on_scores, runs = grid_csv(tmp_path, "cluster", ["--ray-address", cluster.address])
        # a user's plugin reaches the actors on the nodes too (docs/extending.md's example):
        # they check the config, whose configurator only the plugin registers
        plug = bilevel_torchrl.train(
            [*SMALL, *QUICK, "trainer.outer_iterations=1", "executor=ray", "inner.lane_groups=2",
             f"ray.address={cluster.address}", f"run_dir={tmp_path / 'plugin'}"],
            config_name="pendulum", config_dirs=PENDULUM)
    finally:
        ray.shutdown()
        cluster.shutdown()
    # ... and the run it made goes on serially, here (docs/extending.md's example)
    resumed = bilevel_torchrl.train(
        [*SMALL, *QUICK, "trainer.outer_iterations=2", "inner.lane_groups=2",
         f"resume={tmp_path / 'plugin'}"], config_name="pendulum", config_dirs=PENDULUM)
    assert resumed["iterations"] == 2 and resumed["resumed_from"].endswith("ckpt_00000001.pt")
    assert sorted(p["node"] for p in placement) == sorted(n.node_id for n in nodes)
    assert [h["episode_return"] for h in h_ray] == [h["episode_return"] for h in h_serial]
    assert [h["J_mean"] for h in h_ray] == [h["J_mean"] for h in h_serial]
    assert (on, on_scores) == serial_grid  # the grid's CSVs as the runs in one process gave
    assert (runs / "ppo_seed1" / "run_result.json").exists()
    assert plug["iterations"] == 1
