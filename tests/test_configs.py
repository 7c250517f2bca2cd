"""The bi-level configs of configs/ load into their typed dataclasses without losing or
changing a value, and what the docs derive from configs/paper.yaml follows from it."""

import os

import pytest

from bilevel_torchrl.config import compose, load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEGACY = {"inner_sharing", "envs_per_lane", "upper.start_target", "upper.inner_frames"}


def _leaves(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _leaves(v, key + ".")
        else:
            yield key, v


def _norm(v):
    return [_norm(x) for x in v] if isinstance(v, list | tuple) else v


@pytest.mark.parametrize("name", ["default", "smoke", "compare", "paper", "sweep",
                                  "hopper_flagship"])
def test_bilevel_configs_load_every_value_they_give(name):
    raw = compose(name)
    cfg = load_config(raw)
    typed = dict(_leaves(cfg.to_dict()))
    given = {k: v for k, v in _leaves(raw) if k not in LEGACY and v is not None}
    assert len(given) > 50
    lost = sorted(set(given) - set(typed))
    assert lost == [], f"{name}: keys the typed config does not hold: {lost}"
    changed = {k: (v, typed[k]) for k, v in given.items() if _norm(typed[k]) != _norm(v)
               and not (isinstance(v, int | float) and not isinstance(v, bool)
                        and float(typed[k]) == float(v))}
    assert changed == {}, f"{name}: values changed on loading: {changed}"
    # and the typed config loads back to itself
    assert load_config(cfg.to_dict(), warn_renamed=False).to_dict() == cfg.to_dict()


def test_the_budget_docs_derive_from_paper_yaml():
    cfg = load_config(compose("paper"))
    tr, up = cfg.trainer, cfg.upper
    with open(os.path.join(ROOT, "docs", "benchmarks.md")) as f:
        doc = " ".join(f.read().split())  # the prose wraps anywhere

    def spaced(n):
        return f"{n:,}".replace(",", " ")

    transitions = tr.outer_iterations * tr.lanes * up.horizon
    frames = transitions * up.phase_frames
    assert (f"{tr.outer_iterations} x {tr.lanes} lanes x K = {spaced(transitions)} outer "
            f"transitions") in doc
    assert f"{spaced(frames)} inner frames per run, {spaced(frames // cfg.inner.lane_groups)} " \
           f"per learner" in doc
    # two groups, one per core of the 2-core machine it was sized for
    assert cfg.executor == "ray" and cfg.inner.lane_groups == 2 == cfg.ray.num_cpus
