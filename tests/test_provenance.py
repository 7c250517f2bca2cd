"""Every figure names its environment, and the installed environment is the locked one.

Each CSV row written by ``records.atomic_write_csv`` carries the id of the environment
that measured it, described in ``environments.json`` beside the CSV; ``make`` installs the
exact versions of ``requirements.lock`` and ``requirements-torch.lock``, which
``provenance.lock_mismatches`` compares with what is installed (``pip freeze``)."""

import csv
import json
import os
import platform
import re
import tomllib

import torch

from bilevel_torchrl import provenance
from bilevel_torchrl.records import atomic_update_csv, atomic_write_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_each_row_names_the_environment_that_wrote_it(tmp_path):
    path = str(tmp_path / "out" / "x.csv")
    atomic_write_csv([{"seed": 0, "J": 1.5}, {"seed": 1, "J": 2.5, "measured_on": "elsewhere"}], path)
    rows = _rows(path)
    ident = rows[0]["measured_on"]
    assert rows[1]["measured_on"] == "elsewhere"  # a row measured elsewhere keeps its environment
    with open(tmp_path / "out" / "environments.json") as f:
        envs = json.load(f)
    env = envs[ident]
    assert ident == provenance.environment_id(env)
    # the record, against independent readings of the same facts
    assert env["python"] == platform.python_version()
    assert env["torch"] == torch.__version__
    assert env["cores"] == os.cpu_count()
    for p in ("torchrl", "tensordict", "gymnasium", "mujoco", "numpy"):
        assert env[p] == __import__(p).__version__, p
    assert env["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    # a rerun that replaces its own rows keeps the others' environments
    atomic_update_csv([{"seed": 1, "J": 3.0}], path, lambda r: r["seed"] == "1")
    assert [(r["seed"], r["measured_on"]) for r in _rows(path)] == [("0", ident), ("1", ident)]


def test_rows_written_before_environments_were_recorded_are_not_claimed(tmp_path):
    from bilevel_torchrl.experiments.cells import earlier_rows
    from bilevel_torchrl.experiments.doc_tables import environments_table

    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "old.csv").write_text("seed,J\n0,1.5\n1,2.5\n")  # no measured_on column
    assert [r["measured_on"] for r in earlier_rows(str(docs / "old.csv"))] == ["unrecorded"] * 2
    atomic_update_csv([{"seed": 1, "J": 3.0}], str(docs / "old.csv"), lambda r: r["seed"] == "1")
    ident = provenance.current()[0]
    assert [(r["seed"], r["measured_on"]) for r in _rows(docs / "old.csv")] == [
        ("0", provenance.UNRECORDED), ("1", ident)]
    # a row derived from runs of two environments names both; the table lists each
    atomic_write_csv([{"seed": 0, "measured_on": f"{ident} + elsewhere"}], str(docs / "b.csv"))
    table = {row[0]: row[-1] for row in environments_table(str(tmp_path))[1:]}
    assert table == {f"`{ident}`": "b.csv, old.csv", "`elsewhere`": "b.csv",
                     "`(a row without measured_on)`": "old.csv"}


def test_an_arithmetic_setting_gives_another_environment(monkeypatch):
    monkeypatch.delenv("MKL_CBWR", raising=False)
    base = provenance.environment()
    assert "MKL_CBWR" not in base
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    other = provenance.environment()
    assert other["MKL_CBWR"] == "COMPATIBLE"
    assert provenance.environment_id(other) != provenance.environment_id(base)


def test_the_installed_environment_is_the_locked_one():
    """What `make` installed (`pip freeze`) is exactly the lock files' versions."""
    assert provenance.lock_mismatches(ROOT) == []


def test_a_difference_from_the_lock_is_named(tmp_path):
    (tmp_path / "requirements.lock").write_text(
        "numpy==2.4.6 \\\n    --hash=sha256:00\nscipy==1.0 \\\n    --hash=sha256:11\n"
        "six==1.0 \\\n    --hash=sha256:22\n")
    (tmp_path / "requirements-torch.lock").write_text("torch==2.13.0+cpu \\\n    --hash=sha256:33\n")
    have = {"numpy": "2.4.6", "scipy": "1.1", "torch": "2.13.0+cpu", "extra-pkg": "0.1"}
    assert provenance.lock_mismatches(str(tmp_path), have) == [
        "scipy: locked at 1.0, installed 1.1", "six: locked at 1.0, not installed",
        "extra-pkg: installed 0.1, in no lock file"]
    # another build of the same torch release (a CUDA one, `make ... TORCH=`) is no difference
    have = {"numpy": "2.4.6", "scipy": "1.0", "six": "1.0", "torch": "2.13.0+cu130"}
    assert provenance.lock_mismatches(str(tmp_path), have) == []
    have["torch"] = "2.14.0"
    assert provenance.lock_mismatches(str(tmp_path), have) == [
        "torch: locked at 2.13.0+cpu, installed 2.14.0"]


def test_the_lock_pins_every_dependency_with_its_hashes():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        project = tomllib.load(f)["project"]
    wanted = list(project["dependencies"]) + [d for ds in project["optional-dependencies"].values()
                                              for d in ds]
    locked = {}
    for name in provenance.LOCKS:
        locked.update(provenance.read_lock(os.path.join(ROOT, name)))
    names = {provenance.canonical(re.split(r"[\s;<>=!~\[]", d, maxsplit=1)[0]) for d in wanted}
    assert names - set(locked) == set()
    for name in provenance.LOCKS:
        with open(os.path.join(ROOT, name)) as f:
            text = f.read()
        # each pin is followed by at least one sha256 hash before the next pin
        for block in re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 1)[1] if text.startswith("#")
                              else text):
            if re.match(r"[A-Za-z0-9][\w.-]*==", block):
                assert "--hash=sha256:" in block, block.splitlines()[0]
