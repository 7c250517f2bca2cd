"""A fuzzing harness over the config surface: for every field of the typed configs (read
from the dataclasses, not a hand list), extreme, negative, zero, huge, non-finite,
wrong-typed and wrong-length values. Each config is accepted, with every count bounded, or
refused with a ConfigError naming the field; never another exception. Derandomized: the
same examples on every run, a fixed number of them."""

import dataclasses
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bilevel_torchrl._validate import MAX_COUNT
from bilevel_torchrl.config import SECTIONS, BilevelConfig, ConfigError, load_config


def fields_of(cls, prefix=""):
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            yield from fields_of(type(default), f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


FIELDS = sorted(n for n in fields_of(BilevelConfig))
NASTY = st.one_of(
    st.none(), st.booleans(), st.sampled_from([0, -1, 1, 2, 10**9 + 1, 10**30, -(10**30)]),
    st.sampled_from([0.0, -0.5, 0.5, 1e-300, 1e308, -1e308, math.inf, -math.inf, math.nan]),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["", "x", "auto", "1e308", "nan", "ppo", "../..", "os:system"]),
    st.lists(st.sampled_from([0, 1, -1, 0.5, 1e308, math.nan, "a", None]), max_size=4),
    st.dictionaries(st.sampled_from(["a", "field", "low"]), st.integers(-2, 2), max_size=2),
)


def nested(name: str, value) -> dict:
    out = cur = {}
    *heads, last = name.split(".")
    for h in heads:
        cur[h] = {}
        cur = cur[h]
    cur[last] = value
    return out


def counts(cfg, prefix=""):
    """Every int of a built config, by name."""
    for f in dataclasses.fields(cfg):
        val = getattr(cfg, f.name)
        if dataclasses.is_dataclass(val):
            yield from counts(val, f"{prefix}{f.name}.")
        elif isinstance(val, int) and not isinstance(val, bool):
            yield f"{prefix}{f.name}", val


def test_the_harness_covers_every_section():
    assert {n.split(".")[0] for n in FIELDS} >= set(SECTIONS)
    assert len(FIELDS) > 120


@settings(max_examples=400, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(FIELDS), value=NASTY)
def test_any_value_of_any_field_is_accepted_bounded_or_refused_naming_it(name, value):
    try:
        cfg = load_config(nested(name, value))
    except ConfigError as err:
        field = name.split(".")[-1]
        assert any(field in e for e in err.errors), (name, value, err.errors)
        return
    for where, n in counts(cfg):
        assert abs(n) <= MAX_COUNT, (name, value, where, n)


@pytest.mark.parametrize("name", ["trainer.lanes", "upper.phase_frames", "sac.buffer_size",
                                  "trainer.outer_iterations", "inner.envs_per_lane"])
def test_a_huge_count_is_refused_naming_the_field(name):
    with pytest.raises(ConfigError) as err:
        load_config(nested(name, 1e308))
    assert any(name.split(".")[-1] in e and "1e+308" in e for e in err.value.errors)


# ------------------------------------------------------------------ checkpoint entries
@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory):
    from bilevel_torchrl import api

    run = tmp_path_factory.mktemp("fuzz") / "run"
    api.train([*ANALYTIC, f"run_dir={run}"], config_name="smoke")
    return run


ANALYTIC = ["inner=analytic", "trainer.outer_iterations=2", "trainer.lanes=2",
            "trainer.progress=false", "trainer.final_evaluation=false", "trainer.oracle_every=1"]


def _reshaped(state):
    """The configurator's state with its first floating tensor of another shape."""
    import torch

    def walk(d):
        for k, v in d.items():
            if isinstance(v, torch.Tensor) and v.is_floating_point():
                d[k] = torch.zeros(v.numel() + 1)
                return True
            if isinstance(v, dict) and walk(v):
                return True
        return False

    import copy

    out = copy.deepcopy(state)
    assert walk(out)
    return out


MUTATIONS = [("iteration", 10**18), ("iteration", -1), ("iteration", "x"), ("outer_steps", None),
             ("inner_frames", 2.5), ("configurator", None), ("configurator", {}),
             ("configurator", _reshaped), ("grid_J", "x"), ("grid_J", "shape"), ("rng", None),
             ("trainer_gen", "x"), ("history", None), ("groups", [{"file": "groups/x.pt"}])]


def mutated_copy(run_folder, tmp_path, entry: str, value):
    """A copy of ``run_folder`` whose newest checkpoint has ``entry`` set to ``value`` (a
    function of the stored entry, "shape" for a tensor of another shape, or the value)."""
    import shutil

    import torch

    from bilevel_torchrl.checkpoint import load_latest, save_checkpoint

    run = tmp_path / "run"
    shutil.copytree(run_folder, run)
    state, path, _ = load_latest(str(run))
    if callable(value):
        value = value(state[entry])
    elif value == "shape":
        value = torch.zeros(state[entry].numel() + 3)
    state[entry] = value
    save_checkpoint(state, path)
    return run


@pytest.mark.parametrize("entry, value", MUTATIONS, ids=[f"{e}-{i}" for i, (e, _) in
                                                         enumerate(MUTATIONS)])
def test_a_checkpoint_entry_that_does_not_fit_is_one_error_naming_it(analytic_run, tmp_path,
                                                                     entry, value):
    from bilevel_torchrl.checkpoint import CheckpointError
    from bilevel_torchrl.config import compose
    from bilevel_torchrl.factory import make_trainer

    run = mutated_copy(analytic_run, tmp_path, entry, value)
    cfg = load_config(compose("smoke", [*ANALYTIC, f"run_dir={run}"]))
    with pytest.raises(CheckpointError, match=f"checkpoint entry {entry}|lane-group files"):
        make_trainer(cfg, resume=str(run), write=False).close()


def test_a_run_larger_than_the_machine_stops_naming_its_estimate():
    import torch

    from bilevel_torchrl.config import compose
    from bilevel_torchrl.factory import check_memory, make_lanes, memory_estimate
    from bilevel_torchrl.inner import memory

    # the estimate of a replay transition errs high, within 2x of what TorchRL allocates
    cfg = load_config(compose("smoke", ["trainer.lanes=1"]))
    lanes = make_lanes(cfg)
    lanes.configure(torch.zeros(1, 2))
    lanes.train(60)
    learner = lanes.learner
    st = learner.buffer.storage._storage
    real = sum(v.numel() * v.element_size() for v in st.values(True, True)) / cfg.sac.buffer_size
    per = memory.transition_bytes(*memory.env_dims(cfg.env.id))
    assert real <= per <= 2 * real
    # the networks' estimate holds at least the weights, gradients and Adam's moments of
    # every parameter the learner has (counted from its modules, not from the config)
    params = sum(p.numel() for opt in learner.backend.optimizers.values()
                 for group in opt.param_groups for p in group["params"])
    assert memory.network_bytes(cfg.sac, *memory.env_dims(cfg.env.id)) >= 4 * 4 * params > 0
    need, _ = memory_estimate(cfg)
    check_memory(cfg, available=2 * need)  # fits: nothing said
    with pytest.raises(ConfigError, match=r"memory: the run needs about .* GiB \(1 x "
                                          r"sac.buffer_size=10000 transitions"):
        check_memory(cfg, available=need)


def test_wide_networks_a_fine_grid_and_a_big_sac_run_are_refused_by_their_estimate():
    from bilevel_torchrl.config import compose
    from bilevel_torchrl.factory import check_memory
    from bilevel_torchrl.inner import memory
    from bilevel_torchrl.inner.run_config import load_sac_config

    wide = load_config(compose("smoke", ["sac.actor_hidden=[8192,8192,8192]",
                                         "sac.critic_hidden=[8192,8192,8192,8192]"]))
    with pytest.raises(ConfigError, match=r"networks of about .* GiB \(sac.actor_hidden"):
        check_memory(wide, available=8 * 2**30)
    grid = load_config(compose("smoke", ["env=hopper_physics", "trainer.oracle_grid=1001"]))
    with pytest.raises(ConfigError, match=r"an oracle grid of 1002001 points x 9 shifts "
                                          r"\(trainer.oracle_grid"):
        check_memory(grid, available=2**30)
    run = load_sac_config(compose("sac_smoke", ["sac.buffer_size=900000000"]))
    with pytest.raises(ConfigError, match=r"sac.buffer_size=900000000 transitions"):
        memory.check_sac_run(run, available=24 * 2**30)
    memory.check_sac_run(load_sac_config(compose("sac_smoke", [])), available=24 * 2**30)


def test_every_numeric_field_has_a_finite_range():
    """Every real field refuses +-1e300 and every width list a width of a million, naming
    the field (the counts: test_a_huge_count_is_refused_naming_the_field and the harness)."""
    cfg = load_config({})
    loose = []
    for name in FIELDS:
        val = cfg
        for part in name.split("."):
            val = getattr(val, part)
        if isinstance(val, bool):
            continue
        if isinstance(val, float):
            bad = [1e300, -1e300]
        elif isinstance(val, tuple) and val and all(isinstance(w, int) for w in val):
            bad = [[10**6], [8] * 1000]
        else:
            continue
        for x in bad:
            try:
                load_config(nested(name, x))
            except ConfigError as err:
                assert any(name.split(".")[-1] in e for e in err.errors), (name, err.errors)
            else:
                loose.append((name, x if not isinstance(x, list) else len(x)))
    assert not loose, loose


def test_csv_and_json_records_are_strict(tmp_path):
    import json

    from bilevel_torchrl.records import atomic_write_csv, atomic_write_json

    rows = [{"a": math.nan, "b": math.inf, "c": -math.inf, "d": 1.5, "e": "nan-free"}]
    atomic_write_csv(rows, str(tmp_path / "r.csv"), record_environment=False)
    assert (tmp_path / "r.csv").read_text().splitlines()[1] == ",,,1.5,nan-free"
    atomic_write_json({"x": math.nan, "y": [math.inf]}, str(tmp_path / "r.json"))
    def refuse(c):
        raise ValueError(c)

    assert json.loads((tmp_path / "r.json").read_text(), parse_constant=refuse) == \
        {"x": None, "y": [None]}


def test_a_learner_with_non_finite_weights_is_never_saved_as_a_good_checkpoint(tmp_path):
    """A NaN in the SAC learner's Adam moments, poked in after iteration 2's last update (it
    would otherwise reach an action, which the env's guard stops first): iteration 2's
    checkpoint and group file are not written, the message names the entry and the last
    good checkpoint, and that one still loads, finite."""

    from bilevel_torchrl import api
    from bilevel_torchrl.checkpoint import load_checkpoint, load_latest
    from bilevel_torchrl.guards import NonFiniteError, nonfinite_entries
    from bilevel_torchrl.trainer import Callback

    class Poison(Callback):
        def on_outer_step(self, trainer, k, result, step):
            last = trainer.resolved_config["upper"]["horizon"] - 1
            if trainer.iteration == 1 and k == last:  # iteration 2's last outer step
                learner = trainer.executor.groups[0].lower.learner
                opt = next(iter(learner.backend.optimizers.values()))
                moment = next(iter(opt.state.values()))["exp_avg"]
                moment.view(-1)[0] = math.nan

    run = tmp_path / "r"
    with pytest.raises(NonFiniteError, match=r"outer iteration 2: group000_00000002.pt: the lower level's "
                                             r".*exp_avg.* hold NaN or inf.*last good "
                                             r"checkpoint is .*ckpt_00000001.pt"):
        api.train(["trainer.outer_iterations=2", "trainer.lanes=2", "trainer.progress=false",
                   "trainer.final_evaluation=false", "trainer.oracle_every=0",
                   "trainer.figure_every=0", f"run_dir={run}"], config_name="smoke",
                  callbacks=[Poison()])
    state, path, _ = load_latest(str(run))
    assert path.endswith("ckpt_00000001.pt")
    assert sorted(p.name for p in (run / "groups").iterdir()) == \
        [state["groups"][0]["file"].split("/")[-1]]
    kept = load_checkpoint(str(run / state["groups"][0]["file"]))
    assert not nonfinite_entries(kept, skip=("buffer",))  # its storage: allocated, unwritten


def test_overrides_hydra_cannot_read_or_merge_are_named_before_hydra_starts():
    from bilevel_torchrl._structured import override_errors

    errs = override_errors(["upper.start_config={field:0,low:-2}", "trainer.lanes=[1,2",
                            "trainer.configurator_args=[1]", "upper.start_config=[0.1,0.1]",
                            "trainer.configurator_args={step:0.1}", "--config-name", "smoke",
                            "+extra={a:1}"], BilevelConfig)
    assert errs == [
        "upper.start_config: must not be a mapping, got {field:0,low:-2}",
        "trainer.lanes: cannot read the override 'trainer.lanes=[1,2': no viable alternative "
        "at input '[1,2'",
        "trainer.configurator_args: must be a mapping, got [1]"]
