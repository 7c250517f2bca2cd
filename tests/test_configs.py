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


MEASURED_WITH_FORMER = ["compare", "hopper_flagship", "paper", "smoke", "sweep", "teachers",
                        "teachers_hopper"]


@pytest.mark.parametrize("name", MEASURED_WITH_FORMER)
def test_the_configs_measured_with_the_former_learners_keep_them(name):
    # configs/default.yaml's learner changed; the results of these configs were measured
    # with the former one, so each takes configs/former_learners.yaml's fields unless it
    # sets a field itself
    import yaml

    def read(n):
        with open(os.path.join(ROOT, "configs", f"{n}.yaml")) as f:
            return yaml.safe_load(f)

    former, own, default = read("former_learners"), read(name), read("default")
    raw = compose(name)
    checked = 0
    for section, fields in former.items():
        for key, value in fields.items():
            if key in (own.get(section) or {}):
                continue
            assert _norm(raw[section][key]) == _norm(value), f"{name}: {section}.{key}"
            checked += 1
    assert checked >= 5
    # and the default's own learner is another one (else this file would say nothing)
    assert any(_norm(default[s][k]) != _norm(v) for s, f in former.items() for k, v in f.items())
