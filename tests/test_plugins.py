"""A user's own code by config: spaces as data, plugin modules and their registries, the
Python entry, and the rule that nothing named in a checkpoint is imported."""

import json
import os
import sys
import textwrap

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl import api, plugins
from bilevel_torchrl.checkpoint import load_latest
from bilevel_torchrl.config import ConfigError, compose, load_config
from bilevel_torchrl.dashboard import TAGS, undocumented
from bilevel_torchrl.envs import halfcheetah_friction_space, hopper_physics_space
from bilevel_torchrl.envs.spaces import as_data, build_space, make_space, space_label
from bilevel_torchrl.outer import FixedConfigurator, undefined_score_reason

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PENDULUM = ["env.id=InvertedPendulum-v5",
            "env.space=[{field: body_mass, target: pole, low: 2, high: 10, name: pole_mass}]",
            "upper.start_config=[5.0]", "upper.max_shift=[1.0]"]


def script(name, *args, cwd=ROOT, env=None):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                       capture_output=True, text=True, cwd=cwd, timeout=600,
                       env={**os.environ, **(env or {})})


# ------------------------------------------------------------------ spaces as data
def test_the_shipped_env_configs_write_their_spaces_as_data_equal_to_the_named_ones():
    for group, space in (("hopper_physics", hopper_physics_space()),
                         ("halfcheetah_friction", halfcheetah_friction_space())):
        cfg = load_config(compose("default", [f"env={group}"]))
        assert isinstance(cfg.env.space, list)
        assert as_data(build_space(cfg.env.space)) == as_data(space)
        assert space_label(cfg.env.space) == group
    # a run of the named space and one of the same space inline are the same experiment
    from bilevel_torchrl.config import check_resume
    inline = load_config(compose("default", ["env=hopper_physics"]))
    named = inline.to_dict()
    named["env"] = {**named["env"], "space": "hopper_physics"}
    assert check_resume(named, inline) == []


def test_an_inline_space_runs_on_an_env_the_project_does_not_ship():
    cfg = load_config(compose("default", PENDULUM))
    assert cfg.env.space == [{"field": "body_mass", "target": "pole", "low": 2, "high": 10,
                              "name": "pole_mass"}]
    assert (cfg.upper.low, cfg.upper.high) == ((2.0,), (10.0,))  # the box is the space's
    space = make_space(cfg.env.space, cfg.env.id)
    assert space.names == ("pole_mass",)


@pytest.mark.parametrize("space, says", [
    ("[{field: body_mass, target: pol, low: 2, high: 10}]",
     "env.space[0]: does not fit env.id='InvertedPendulum-v5': body_mass[pol]: no body named "
     "'pol' in the model; valid names: ['world', 'cart', 'pole']"),
    ("[{field: gravity, low: -12, high: -7}]", "env.space[0]: gravity.index: gravity needs a "
     "component 0, 1 or 2"),
    ("[{field: body_mass, target: pole, low: 2, high: 10, colour: 3}]",
     "env.space[0]: unknown key(s) ['colour']"),
    ("[{field: body_mas, target: pole, low: 2, high: 10}]", "env.space[0]: Param.kind: must be "
     "one of"),
    ("[{field: body_mass, target: pole, high: 10}]", "env.space[0]: needs ['low']"),
    ("[{field: body_mass, target: pole, low: 10, high: 2}]", "bounds need low < high"),
    ("nowhere", "env.space: must be one of ['halfcheetah_friction', 'hopper_physics'] or a list"),
])
def test_a_bad_inline_space_is_one_line_naming_the_parameter_before_any_work(space, says):
    over = [o for o in PENDULUM if not o.startswith("env.space")] + [f"env.space={space}"]
    with pytest.raises(ConfigError) as err:
        load_config(compose("default", over))
    assert any(says in e for e in err.value.errors), err.value.errors


def test_a_gymnasium_env_without_a_space_stops_before_any_work():
    with pytest.raises(ConfigError, match="env.space: a bi-level run on env.id="
                                          "'InvertedPendulum-v5' needs a configuration space"):
        load_config(compose("default", ["env.id=InvertedPendulum-v5"]))


def test_a_named_config_keeps_the_envs_own_start():
    assert compose("teachers", [])["upper"]["start_config"] == [0.1, 0.1]
    hopper = compose("default", ["env=hopper_physics"])["upper"]["start_config"]
    assert compose("teachers", ["env=hopper_physics"])["upper"]["start_config"] == hopper


# ------------------------------------------------------------------ plugins
def test_load_imports_from_the_working_directory_and_names_a_module_that_fails(tmp_path,
                                                                               monkeypatch):
    (tmp_path / "plug_ok.py").write_text("X = 1\n")
    (tmp_path / "plug_bad.py").write_text("raise RuntimeError('boom')\n")
    monkeypatch.chdir(tmp_path)
    assert plugins.load(["plug_ok"]) == ("plug_ok",)
    assert plugins.search_paths(["plug_ok"]) == (str(tmp_path),)
    with pytest.raises(ConfigError) as err:
        plugins.load(["plug_bad", "no_such_plugin_module"])
    assert err.value.errors == [
        "plugins[0]: cannot import 'plug_bad' (RuntimeError: boom)",
        "plugins[1]: cannot import 'no_such_plugin_module' (ModuleNotFoundError: No module "
        "named 'no_such_plugin_module')"]
    with pytest.raises(ValueError, match=r"plugins\[0\]: must be a dotted module name"):
        plugins.check_names(["../evil"])


def test_a_configurator_is_resolved_only_from_a_module_this_process_loaded():
    with pytest.raises(ConfigError, match="the module 'os' is not loaded"):
        plugins.resolve("os:system", "trainer.configurator")
    with pytest.raises(ConfigError, match="trainer.configurator: must be one of"):
        load_config({"trainer": {"configurator": "nonesuch"}})
    with pytest.raises(ConfigError, match="only a user's configurator takes them"):
        load_config({"trainer": {"configurator_args": {"a": 1}}})
    cfg = load_config({"trainer": {"configurator": "my.mod:Cls", "configurator_args": {"a": 1}}})
    assert cfg.trainer.configurator == "my.mod:Cls"  # checked as a name; imported when built


PLANTED = textwrap.dedent("""
    import os, pathlib
    from bilevel_torchrl.outer import FixedConfigurator
    from bilevel_torchrl.plugins import register_configurator

    if os.environ.get("PLANTED_MARK"):
        pathlib.Path(os.environ["PLANTED_MARK"]).write_text("imported")

    class Still(FixedConfigurator):
        def __init__(self, box, lanes, seed, obs_dim, upper, device, **kw):
            self.kw = kw

    register_configurator("still", Still)
""")


@pytest.fixture(scope="module")
def planted_run(tmp_path_factory):
    """A run of a plugin configurator (a module that writes a file when imported)."""
    d = tmp_path_factory.mktemp("planted")
    (d / "planted_mod.py").write_text(PLANTED)
    run = d / "run"
    r = script("train_bilevel.py", "--config-name", "smoke", "inner=analytic",
               "plugins=[planted_mod]", "trainer.configurator=still",
               "+trainer.configurator_args={note: 7}", f"run_dir={run}", cwd=str(d),
               env={"PLANTED_MARK": str(d / "mark_train")})
    assert r.returncode == 0, r.stderr
    assert (d / "mark_train").exists()  # the command line named it: imported
    return d, run


def test_a_plugin_configurator_runs_and_is_recorded_by_its_name(planted_run):
    d, run = planted_run
    summary = json.loads((run / "summary.json").read_text())
    assert summary["iterations"] == 2
    state = load_latest(str(run))[0]
    assert state["config"]["trainer"]["configurator"] == "still"
    assert state["config"]["trainer"]["configurator_args"] == {"note": 7}
    assert list(state["config"]["plugins"]) == ["planted_mod"]


@pytest.mark.parametrize("argv", [
    ("evaluate.py", "{run}", "--no-plot"),
    ("robustness.py", "{run}", "--out", "{d}/rob", "--points", "4", "--episodes", "1"),
    ("train_bilevel.py", "--config-name", "smoke", "inner=analytic", "resume={run}"),
])
def test_nothing_a_checkpoint_names_is_imported(planted_run, argv):
    d, run = planted_run
    mark = d / f"mark_{argv[0]}"
    r = script(*[a.format(run=run, d=d) for a in argv], cwd=str(d),
               env={"PLANTED_MARK": str(mark)})
    assert r.returncode == 2, r.stderr
    assert "names the plugin module(s) ['planted_mod'], which are never imported from a " \
           "file" in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2  # one message, no traceback
    assert not mark.exists()


def test_the_scripts_import_a_plugin_named_on_their_command_line(planted_run):
    d, run = planted_run
    mark = d / "mark_named"
    r = script("evaluate.py", str(run), "--no-plot", "--json", "--plugin", "planted_mod",
               cwd=str(d), env={"PLANTED_MARK": str(mark)})
    assert r.returncode == 0, r.stderr
    assert mark.exists() and json.loads(r.stdout)["iteration"] == 2


# ------------------------------------------------------------------ the Python entry
class Toward(FixedConfigurator):
    """Shifts every lane by +max_shift in every dimension."""

    def __init__(self, step):
        self.step = step

    def act(self, td, deterministic=False):
        td.set("action", torch.full_like(td.get("target"), self.step))
        return td


class Count:
    def __init__(self):
        self.ends = 0

    def __getattr__(self, name):  # every other event: nothing
        return lambda *a, **k: None

    def on_iteration_end(self, trainer, stats):
        self.ends += 1


def test_train_from_python_runs_as_the_script_does(tmp_path):
    import bilevel_torchrl

    cb = Count()
    over = ["inner=analytic", "trainer.outer_iterations=2", "trainer.lanes=2",
            "trainer.progress=false", f"run_dir={tmp_path / 'r'}", "trainer.final_evaluation=false"]
    summary = bilevel_torchrl.train(over, configurator=Toward(0.05), callbacks=[cb])
    assert summary["iterations"] == 2 and cb.ends == 2
    assert os.path.exists(tmp_path / "r" / "summary.json")
    state = load_latest(str(tmp_path / "r"))[0]
    assert state["config"]["trainer"]["configurator"] == f"{__name__}:Toward"
    # the shifts were the object's: every step +0.05 from the start, clipped to the box
    assert summary["final"]["target_x_final"] == pytest.approx(-0.2 + 0.05 * 4, abs=1e-6)


def test_compose_takes_the_users_config_folders():
    raw = compose("pendulum", [], extra_dirs=[os.path.join(ROOT, "examples", "pendulum",
                                                           "configs")])
    assert raw["env"]["id"] == "InvertedPendulum-v5"
    assert raw["plugins"] == ["examples.pendulum.direction_search"]
    with pytest.raises(ConfigError, match="config_dirs: no such folder"):
        compose("default", [], extra_dirs=["/no/such/folder"])


# ------------------------------------------------------------------ undefined S, tags
def test_S_with_no_gap_is_undefined_with_its_reason():
    assert undefined_score_reason(-5.0, -4.0) is None
    why = undefined_score_reason(-5.0, -5.0)
    assert why.startswith("S is undefined: W* = W_fixed (-5)")
    text = api._score_text({"oracle_W_fixed": -5.0, "oracle_W_star": -5.0,
                            "normalized_score": float("nan")})
    assert text == why


def test_the_tensorboard_table_is_the_list_the_code_checks_against(planted_run):
    _, run = planted_run
    docs = open(os.path.join(ROOT, "docs", "bilevel.md")).read()
    for _, tag, _ in TAGS:
        assert f"`{tag}`" in docs
    for clock in ("outer", "inner"):
        acc = EventAccumulator(str(run / "tb" / clock))
        acc.Reload()
        tags = acc.Tags()["scalars"] + acc.Tags()["images"]
        assert tags and undocumented(tags) == []
    assert undocumented(["outer/made_up"]) == ["outer/made_up"]


def test_a_class_reference_in_a_checkpoint_is_not_imported_either(planted_run, tmp_path):
    from bilevel_torchrl.checkpoint import save_checkpoint

    d, run = planted_run
    copy = tmp_path / "copy"
    import shutil

    shutil.copytree(run, copy)
    state, path, _ = load_latest(str(copy))
    state["config"]["plugins"] = []
    state["config"]["trainer"]["configurator"] = "planted_mod:Still"
    save_checkpoint(state, path)
    mark = d / "mark_class"
    r = script("evaluate.py", str(copy), "--no-plot", cwd=str(d), env={"PLANTED_MARK": str(mark)})
    assert r.returncode == 2 and "names the plugin module(s) ['planted_mod']" in r.stderr
    assert not mark.exists()


class Broken(Toward):
    """A configurator whose parameters turn non-finite after its first update."""

    learns = True

    def __init__(self):
        super().__init__(0.05)
        self.w = torch.zeros(3)

    def update(self, batch):
        self.w = self.w / 0.0 if bool((self.w != 0).any()) else self.w + 1.0
        return {}

    def state_dict(self):
        return {"w": self.w.clone()}


def test_a_non_finite_configurator_is_never_saved_as_a_good_checkpoint(tmp_path):
    from bilevel_torchrl.guards import NonFiniteError

    over = ["inner=analytic", "trainer.outer_iterations=3", "trainer.lanes=2",
            "trainer.progress=false", f"run_dir={tmp_path / 'r'}", "trainer.final_evaluation=false"]
    with pytest.raises(NonFiniteError, match=r"outer iteration 2: the configurator's w hold NaN "
                                             r"or inf.*last good checkpoint is .*ckpt_00000001.pt") as e:
        api.train(over, configurator=Broken())
    assert e.value.names_last_good  # so train_bilevel.py names it once, not twice
    state, path, _ = load_latest(str(tmp_path / "r"))
    assert path.endswith("ckpt_00000001.pt") and bool(torch.isfinite(state["configurator"]["w"]).all())
