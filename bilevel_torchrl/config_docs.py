"""The config reference (docs/config.md), generated from the dataclasses' field docstrings.

    python -m bilevel_torchrl.config_docs > docs/config.md

A test checks that docs/config.md is what this prints, so the reference
cannot drift from the code.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap

from .config import BilevelConfig, InnerConfig
from .envs import InnerEnvConfig, ReacherConfig
from .inner import HuRLConfig, SACConfig
from .inner.run_config import InnerTrainConfig
from .lower import RayConfig
from .outer import PPOConfig, TeacherConfig
from .trainer import TrainerConfig
from .upper import UpperConfig


def field_docs(cls) -> dict[str, str]:
    """The string literal under each field of a dataclass, by field name."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:] + [None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and \
                isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant) \
                and isinstance(nxt.value.value, str):
            out[node.target.id] = " ".join(nxt.value.value.split())
    return out


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        val = f.default
    elif f.default_factory is not dataclasses.MISSING:
        val = f.default_factory()
        if dataclasses.is_dataclass(val):
            return "(section)"
    else:
        return "(required)"
    if isinstance(val, tuple):
        val = list(val)
    return f"`{val!r}`".replace("'", '"') if isinstance(val, str) else f"`{val}`"


def section(title: str, cls, prefix: str) -> str:
    docs = field_docs(cls)
    lines = [f"## `{prefix.rstrip('.') or 'top level'}` — {cls.__module__}.{cls.__name__}", "",
             " ".join((cls.__doc__ or "").split()), "",
             "| field | default | meaning |", "| --- | --- | --- |"]
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(f.default_factory() if f.default_factory is not
                                    dataclasses.MISSING else None):
            continue
        doc = docs.get(f.name, "").replace("|", "\\|")
        lines.append(f"| `{prefix}{f.name}` | {_default(f)} | {doc} |")
    return "\n".join(lines) + "\n"


def config_reference() -> str:
    head = (
        "# Config reference\n\n"
        "Generated from the dataclasses (`python -m bilevel_torchrl.config_docs > docs/config.md`).\n"
        "Each section is one key of `configs/*.yaml`; override any field on the command line,\n"
        "e.g. `python scripts/train_bilevel.py upper.lambda_cost=0.2 trainer.lanes=8`.\n"
        "Each dataclass is its section's schema: OmegaConf merges the composed config into it\n"
        "as a structured config (types checked and converted: a YAML list becomes the tuple\n"
        "a field holds, Hydra's `1e5` an int where the field is an int), the dataclass checks\n"
        "the values, and a bad or unknown field stops the run before any work, with every\n"
        "bad field of every section listed (`bilevel_torchrl/_structured.py`).\n"
        "`scripts/train_bilevel.py` reads the sections below but `train`;\n"
        "`scripts/train_sac.py` reads `run_dir`, `env`, `sac` and `train`.\n\n"
        "Time units: an *inner frame* is one env step of one sub-env; an *inner phase* is the\n"
        "N = `upper.phase_frames` frames per lane after a configuration change; an *outer\n"
        "step* is one configuration change and its inner phase; an *outer episode* is K =\n"
        "`upper.horizon` outer steps; an *outer iteration* is one configurator update over\n"
        "`trainer.lanes` x K outer steps.\n\n"
        "In a bi-level run the factory sets `sac.seed`, `sac.device`, `sac.num_envs`,\n"
        "`reacher.num_envs` and `reacher.device` from `trainer.seed`, `device` and\n"
        "`trainer.lanes` x `envs_per_lane`; `reacher.bounds` must equal `upper.bounds`.\n\n"
    )
    parts = [
        section("run", BilevelConfig, ""),
        section("inner", InnerConfig, "inner."),
        section("reacher", ReacherConfig, "reacher."),
        section("upper", UpperConfig, "upper."),
        section("ppo", PPOConfig, "ppo."),
        section("teacher", TeacherConfig, "teacher."),
        section("sac", SACConfig, "sac."),
        section("hurl", HuRLConfig, "sac.hurl."),
        section("env", InnerEnvConfig, "env."),
        section("trainer", TrainerConfig, "trainer."),
        section("ray", RayConfig, "ray."),
        section("train", InnerTrainConfig, "train."),
    ]
    return head + "\n".join(parts)


if __name__ == "__main__":
    print(config_reference(), end="")
