"""The bi-level configs of configs/ load and validate; paper.yaml is seed 000's setting."""

import pytest

from bilevel_torchrl.config import compose, load_config


@pytest.mark.parametrize("name", ["default", "smoke", "compare", "paper", "sweep"])
def test_bilevel_configs_validate(name):
    load_config(compose(name))


def test_paper_is_seed_000s_setting_on_two_ray_groups():
    cfg = load_config(compose("paper"))
    assert cfg.upper.horizon == 10 and cfg.upper.reset_mode == "uniform"
    assert cfg.upper.bounds == 0.25 and cfg.upper.objective == "cooperative"
    assert cfg.executor == "ray" and cfg.inner.lane_groups == 2 and cfg.ray.num_cpus == 2
    assert cfg.trainer.lanes % cfg.inner.lane_groups == 0
