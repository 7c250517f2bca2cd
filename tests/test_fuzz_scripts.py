"""The fuzzing harness at the scripts, as a user runs them: every field of the configs (read
from the dataclasses) given a nasty value on train_bilevel.py's and train_sac.py's command
lines, nasty arguments for evaluate.py, robustness.py and bilevel_vi.py (read from their
parsers), and checkpoint entries that do not fit, through evaluate.py and robustness.py.
Each child runs under an address-space cap (``resource.setrlimit``) and a time budget. It
must end with exit 0, or with exit 2 and an error naming the field (the argument, the
checkpoint entry), never a traceback. A child still running at its budget is a run that
was asked to be long: it passes only when the config is one the checker accepts.
Derandomized: the same examples on every run, a fixed number of them
(``BILEVEL_FUZZ_SCALE=K`` for K times as many)."""

import math
import os
import runpy
import subprocess
import sys

import pytest
from _script import run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz import FIELDS, MUTATIONS, NASTY, fields_of, mutated_copy

from bilevel_torchrl.config import ConfigError, compose, load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CAP = 3 * 2**30  # bytes a child may map beyond the imports it starts with
BUDGET = 25.0    # seconds
#: ``BILEVEL_FUZZ_SCALE=K`` runs K times the examples (a deeper search by hand; the suite: 1).
SCALE = int(os.environ.get("BILEVEL_FUZZ_SCALE", "1"))
FUZZ = dict(derandomize=True, deadline=None, database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def hydra_value(x) -> str:
    """``x`` written as a Hydra override's value."""
    if x is None:
        return "null"
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf") if math.isinf(x) \
            else repr(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, str):
        return "'" + x.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(x, list | tuple):
        return "[" + ",".join(hydra_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{" + ",".join(f"{k}:{hydra_value(v)}" for k, v in x.items()) + "}"
    raise TypeError(x)


def script(name: str, args: list[str], cwd) -> subprocess.CompletedProcess | None:
    """The script's run, or None when it ran past :data:`BUDGET`."""
    try:
        return run([sys.executable, os.path.join(ROOT, "scripts", name), *args], cwd=str(cwd),
                   timeout=BUDGET, extra_bytes=CAP)
    except subprocess.TimeoutExpired:
        return None


def assert_ended_well(res, names: list[str], valid, what) -> None:
    if res is None:
        assert valid(), f"{what}: ran past {BUDGET} s though the checker refuses it"
        return
    assert "Traceback" not in res.stderr, f"{what}:\n{res.stderr[-3000:]}"
    assert res.returncode in (0, 2), f"{what}: exit {res.returncode}\n{res.stderr[-3000:]}"
    if res.returncode == 2:
        assert any(n in res.stderr for n in names), f"{what}: names none of {names}:\n" \
                                                    f"{res.stderr[-2000:]}"


def accepts(loader, config_name: str, over: list[str]):
    """Whether the checker (``loader`` of the composed config) takes ``over``, asked late."""
    def valid() -> bool:
        try:
            loader(compose(config_name, over))
            return True
        except ConfigError:
            return False

    return valid


BILEVEL = ["inner=analytic", "trainer.outer_iterations=1", "trainer.lanes=2",
           "trainer.progress=false", "trainer.final_evaluation=false", "trainer.tensorboard=false",
           "trainer.figure_every=0", "trainer.oracle_every=1", "run_dir=run"]


def _without(base: list[str], name: str) -> list[str]:
    head = name.split(".")[0]
    return [o for o in base if o.split("=")[0] not in (name, head) and
            not (name.startswith("inner.") and o == "inner=analytic")]


@settings(max_examples=10 * SCALE, **FUZZ)
@given(name=st.sampled_from(FIELDS), value=NASTY)
def test_train_bilevel_ends_with_exit_0_or_a_line_naming_the_field(tmp_path_factory, name, value):
    cwd = tmp_path_factory.mktemp("bilevel")
    over = [*_without(BILEVEL, name), f"{name}={hydra_value(value)}"]
    res = script("train_bilevel.py", ["--config-name", "smoke", *over], cwd)
    assert_ended_well(res, [name.split(".")[-1]], accepts(load_config, "smoke", over),
                      f"{name}={value!r}")


def _sac_fields():
    from bilevel_torchrl.inner.run_config import SACRunConfig

    return sorted(n for n in fields_of(SACRunConfig) if not n.startswith("sac.hurl.mc_path"))


SAC = ["train.total_frames=150", "train.eval_every=0", "train.eval_episodes=1",
       "train.progress=false", "train.checkpoint_every=0", "sac.init_random_frames=50",
       "sac.frames_per_batch=50", "sac.buffer_size=1000", "run_dir=run"]


@settings(max_examples=5 * SCALE, **FUZZ)
@given(name=st.sampled_from(_sac_fields()), value=NASTY)
def test_train_sac_ends_with_exit_0_or_a_line_naming_the_field(tmp_path_factory, name, value):
    from bilevel_torchrl.inner.run_config import load_sac_config

    cwd = tmp_path_factory.mktemp("sac")
    over = [o for o in SAC if o.split("=")[0] != name] + [f"{name}={hydra_value(value)}"]
    res = script("train_sac.py", ["--config-name", "sac_smoke", *over], cwd)
    assert_ended_well(res, [name.split(".")[-1]], accepts(load_sac_config, "sac_smoke", over),
                      f"{name}={value!r}")


# ------------------------------------------------------------------ script arguments
@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory):
    """A finished analytic run (as tests/test_fuzz.py's), written by the script."""
    from test_fuzz import ANALYTIC

    cwd = tmp_path_factory.mktemp("finished")
    res = script("train_bilevel.py", ["--config-name", "smoke", *ANALYTIC, "run_dir=run",
                                      "trainer.tensorboard=false"], cwd)
    assert res is not None and res.returncode == 0, res and res.stderr[-2000:]
    return cwd / "run"


def parser_of(name: str):
    """The script's argparse parser, caught as its ``main`` builds it (``parse_args`` is
    stopped before any work)."""
    import argparse

    seen = []
    real_parse = argparse.ArgumentParser.parse_args

    def catch(self, *a, **k):
        seen.append(self)
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = catch
    argv = sys.argv
    try:
        sys.argv = [name]
        mod = runpy.run_path(os.path.join(ROOT, "scripts", name), run_name="fuzzed")
        with pytest.raises(SystemExit):
            mod["main"]()
    finally:
        argparse.ArgumentParser.parse_args = real_parse
        sys.argv = argv
    (parser,) = seen
    return parser


def options(name: str) -> list[tuple[str, object]]:
    """The script's optional arguments ``(flag, action)``, read from its parser."""
    return [(a.option_strings[0], a) for a in parser_of(name)._actions
            if a.option_strings and a.option_strings[0] not in ("-h", "--help")]


ARG_VALUES = st.sampled_from(["-1", "0", "1", "2", "1000000000", "1e308", "nan", "-inf", "x", "",
                              "../..", "cuda:7", "os:system", "127.0.0.1:1"])
#: Each script's positional arguments and its base options (a fuzzed option replaces its own).
SCRIPTS = {"evaluate.py": lambda run, out: ([str(run)], {"--no-plot": None}),
           "robustness.py": lambda run, out: ([str(run)], {"--out": str(out)}),
           "bilevel_vi.py": lambda run, out: ([], {"--out": str(out)})}


def argv_of(name: str, run, out, flag: str | None = None, value=None, takes_value=True):
    positional, opts = SCRIPTS[name](run, out)
    if flag is not None:
        opts[flag] = value if takes_value else None
    return [*positional, *(x for k, v in opts.items() for x in ((k,) if v is None else (k, v)))]


ARGS = [(s, flag, a) for s in SCRIPTS for flag, a in options(s)
        if flag not in ("--executor", "--ray-address")]


@settings(max_examples=10 * SCALE, **FUZZ)
@given(case=st.sampled_from(ARGS), value=ARG_VALUES)
def test_a_script_argument_ends_with_exit_0_or_a_line_naming_it(analytic_run, tmp_path_factory,
                                                                case, value):
    name, flag, action = case
    cwd = tmp_path_factory.mktemp("args")
    res = script(name, argv_of(name, analytic_run, cwd / "out", flag, value, action.nargs != 0),
                 cwd)
    # a value argparse and the script take is a request: past the budget is a long run
    assert_ended_well(res, [flag, action.dest], lambda: True, f"{name} {flag} {value!r}")


# ------------------------------------------------------------------ checkpoint entries
@pytest.mark.parametrize("name", ["evaluate.py", "robustness.py"])
@pytest.mark.parametrize("entry, value", [MUTATIONS[i] for i in (7, 13)],
                         ids=lambda x: str(x)[:12] if not callable(x) else x.__name__)
def test_a_checkpoint_entry_that_does_not_fit_stops_the_script_naming_it(analytic_run, tmp_path,
                                                                         name, entry, value):
    run = mutated_copy(analytic_run, tmp_path, entry, value)
    res = script(name, argv_of(name, run, tmp_path / "out"), tmp_path)
    assert res is not None
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    assert res.returncode == 2 and (f"checkpoint entry {entry}" in res.stderr or
                                    "lane-group files" in res.stderr), res.stderr[-2000:]


# ------------------------------------------------------------------ every script's parser
ARGPARSE_SCRIPTS = sorted(
    f for f in os.listdir(os.path.join(ROOT, "scripts")) if f.endswith(".py") and
    "argparse" in (text := open(os.path.join(ROOT, "scripts", f)).read()) and
    "hydra.main" not in text)
NASTY_ARGS = ["-1", "0", "1e308", "nan", "inf", "-inf", "1000000000000", "x", ""]


@pytest.mark.parametrize("name", ARGPARSE_SCRIPTS)
def test_every_argument_of_every_script_is_bounded_or_refused_naming_it(name, capsys):
    """Each argument of each argparse script, given each nasty value: refused by argparse
    with exit 2 naming the argument, or parsed into a bounded value (a finite number within
    the config's ranges, a non-empty path)."""
    from bilevel_torchrl._validate import MAX_COUNT, MAX_REAL

    parser = parser_of(name)
    required = [x for a in parser._actions if a.required or (not a.option_strings and
                                                           a.nargs not in ("?", "*"))
                for x in ((a.option_strings[0], "x") if a.option_strings else ("x",))]
    loose = []
    for action in parser._actions:
        if not action.option_strings or action.nargs == 0 or action.type is None:
            continue
        flag = action.option_strings[0]
        for value in NASTY_ARGS:
            try:
                ns = parser.parse_args([*required, flag, value])
            except SystemExit as err:
                said = capsys.readouterr().err
                assert err.code == 2 and flag in said, (name, flag, value, said)
                continue
            got = getattr(ns, action.dest)
            for x in got if isinstance(got, list) else [got]:
                if isinstance(x, int) and not isinstance(x, bool):
                    ok = abs(x) <= MAX_COUNT
                elif isinstance(x, float):
                    ok = math.isfinite(x) and abs(x) <= MAX_REAL
                else:
                    ok = not isinstance(x, str) or x.strip() != ""
                if not ok:
                    loose.append((flag, value, x))
    assert not loose, (name, loose)
