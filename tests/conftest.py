"""Suite-wide settings."""

import pytest
import torch

# The tests run many tiny tensor ops; on a 2-core machine a second intra-op thread
# only adds synchronisation (measured: 25-configuration VI 0.8 s with 2 threads,
# 0.016 s with 1, under load). Benchmarks and training scripts keep torch's default.
torch.set_num_threads(1)


# A process that has run Ray (its gRPC threads and state) cannot be forked safely: once a
# test starts Ray here, tests/_script.py runs scripts as fresh interpreters. The tests that
# start Ray in this process run last, so that most scripts still run as cheap forks.
def _flag_ray() -> None:
    import os

    import ray

    init = ray.init

    def flagged(*args, **kwargs):
        os.environ["BILEVEL_TEST_RAY_USED"] = "1"
        return init(*args, **kwargs)

    ray.init = flagged


_flag_ray()
RAY_IN_PROCESS = ("test_ray.py", "test_ray_cluster.py", "under_the_ray_executor")


#: Files whose tests take the longest, started first so that short tests fill the workers'
#: tails; the Ray ones still come last (after Ray in a worker, scripts run unforked).
SLOW_FIRST = ("test_sweep_cost.py", "test_hurl_faithful.py", "test_example.py", "test_report.py",
              "test_runner.py", "test_faults.py", "test_summaries.py", "test_gym_envs.py",
              "test_fuzz_scripts.py")


def pytest_collection_modifyitems(items):
    items.sort(key=lambda it: (any(k in it.nodeid for k in RAY_IN_PROCESS),
                               it.path.name not in SLOW_FIRST))


@pytest.fixture(scope="session")
def serial_grid(tmp_path_factory):
    """tests/test_runner.py's grid run one after another in this process: the CSVs every
    placement of the experiment runner must give."""
    from test_runner import grid_csv

    return grid_csv(tmp_path_factory.mktemp("grid"), "serial", [])[:2]
