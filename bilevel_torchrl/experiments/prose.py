"""Numbers in the prose of the docs: a measurement is rendered from its data or it is not there.

The docs hold three kinds of text that may carry measured numbers, each rendered by
``scripts/report.py`` from the data: tables (``<!-- table NAME: ... -->``), inline values
(``<!-- value NAME -->...<!-- end value -->``) and code (fenced blocks and code spans, which
hold commands, config values and program output, not claims). :func:`measurements` finds
every number outside those that looks like a measurement: a decimal number, a time (s, ms,
min, h), a percentage or a ratio (``1.4x``). :data:`ALLOWED` names the few constants that
prose may state, each with the reason it is not a measurement. ``tests/test_report.py``
fails on any other.
"""

from __future__ import annotations

import re

# Constants of the problem or of a config, not measurements: the token, and why.
ALLOWED: dict[str, str] = {
    "0.25": "the half-width of Reacher's target box [-0.25, 0.25]^2 (seed 000)",
    "0.21": "Reacher's arm reach, 0.1 + 0.11 m (the model's link lengths)",
    "0.1": "Reacher's first link length (m), and lambda_cost 0.1 of seed 000's runs",
    "0.11": "Reacher's second link length (m)",
    "0.9": "a goal stated by an issue (S >= 0.9), not a result",
    "0.95": "a goal stated by an issue (S IQM >= 0.95), not a result",
    "0.8": "a goal stated by an issue (no seed below S 0.8), not a result",
    "95%": "the level of a confidence interval",
    "0.5": "a probability of improvement of one half (no difference), and seed 000's lambda_cost",
}

# Pages generated whole from code, checked by their own test, not prose written by hand.
GENERATED: dict[str, str] = {
    "docs/config.md": "the dataclasses' field docstrings (python -m bilevel_torchrl.config_docs; "
                      "tests/test_bilevel_scripts.py checks it)",
}

_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
_TABLE = re.compile(r"<!-- table (?P<name>[\w-]+):[^\n]*-->\n.*?<!-- end table (?P=name) -->", re.S)
_VALUE = re.compile(r"<!-- value (?P<name>[\w.-]+) -->.*?<!-- end value -->", re.S)
_COMMENT = re.compile(r"<!--.*?-->", re.S)
_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"\]\([^)\s]*\)")   # a link's target (a path may hold a number)
# a decimal (not part of a version such as 2.13.0), or a number with a unit of time or a
# percent sign, or an "x" of a ratio written against it (1.4x; "45 x 4" is a product)
_UNIT = r"(?:\s?(?:%|s\b|ms\b|min\b|minutes\b|seconds\b|hours\b|h\b)|x\b)"
_NUMBER = re.compile(rf"(?<![\w.])(?:\d+\.\d+(?![\w.]*\d){_UNIT}?|\d+{_UNIT})")


# a number that labels a part of a paper or a page (Prop. 4.2, Section 5.1), not a measurement
_LABEL = re.compile(r"(?:Prop\.|Proposition|Cor\.|Corollary|Theorem|Thm\.|Lemma|Section|Sec\.|"
                    r"Eq\.|eq\.|Table|Figure|Fig\.|Appendix|Algorithm|Alg\.|§)\s*\(?$")


def _blank(m: re.Match) -> str:
    """The match replaced by its newlines, so that line numbers stay."""
    return "\n" * m.group(0).count("\n")


def prose(text: str) -> str:
    """``text`` with rendered tables, inline values, comments, code and link targets blanked
    (line numbers kept)."""
    for rx in (_FENCE, _TABLE, _VALUE, _COMMENT, _CODE, _LINK):
        text = rx.sub(_blank, text)
    return text


def measurements(text: str, allowed=ALLOWED) -> list[tuple[int, str]]:
    """``(line, token)`` for every number of ``text``'s prose that looks like a measurement
    and is not in ``allowed``."""
    out = []
    for i, line in enumerate(prose(text).split("\n"), 1):
        for m in _NUMBER.finditer(line):
            tok = re.sub(r"\s", "", m.group(0))
            if tok not in allowed and not _LABEL.search(line[:m.start()]):
                out.append((i, tok))
    return out
