"""The example outputs in the README and docs, made by the commands they show, so they cannot go stale.

    python tests/docs_examples.py            # check: exit 1 and name every block that differs
    python tests/docs_examples.py --write    # regenerate the blocks in place

A generated block sits between ``<!-- generated: NAME -->`` and ``<!-- end: NAME -->`` in its file; the
text between is what :data:`BLOCKS` makes of NAME. The fault table's reaction times are checked against the
fault scenarios they name (``tests/test_docs_examples.py``). CI runs the check as a test.
"""

from __future__ import annotations

import re
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _table3() -> str:
    from dctsim.scenarios.reports.text import format_table
    from dctsim.scenarios.studies.table3 import run_table3

    table = "\n".join(line.rstrip() for line in format_table(run_table3()).splitlines())
    return f"```\n{table}\n```"


def _status() -> str:
    from dctsim.scenarios.studies.table3 import run_table3, summary

    s = summary(run_table3())
    return textwrap.fill(
        f"**Status:** {s['within_5_percent']} of the paper's 36 Table 3 durations within ±5 % (all 12 "
        f"open-loop rows within ±{s['open_loop_worst_error_percent']:.1f} %), "
        f"{s['differences_with_the_papers_sign']} of its {s['differences_over_1_ms']} differences with "
        "open loop with the paper's sign — the misses and their causes, and what a passive tool can and "
        "cannot do for the paper's control-tool rows, are in [docs/table3.md](docs/table3.md).",
        width=110,
        break_on_hyphens=False,
    )


#: block name → (file, what makes it)
BLOCKS: dict[str, tuple[str, Callable[[], str]]] = {
    "table3": ("docs/table3.md", _table3),
    "status": ("README.md", _status),
}


def _pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- generated: {name} -->\n)(.*?)(\n<!-- end: {name} -->)", re.S)


def stale(write: bool = False) -> list[str]:
    """The blocks whose text is not what their command makes now (rewritten in place with ``write``)."""
    out = []
    for name, (file, make) in BLOCKS.items():
        path = ROOT / file
        text = path.read_text(encoding="utf-8")
        match = _pattern(name).search(text)
        if match is None:
            out.append(f"{file}: no block {name!r}")
            continue
        wanted = make()
        if match.group(2) != wanted:
            out.append(f"{file}: block {name!r} is stale")
            if write:
                text = text[: match.start(2)] + wanted + text[match.end(2) :]
                path.write_text(text, encoding="utf-8")
    return out


if __name__ == "__main__":
    problems = stale(write="--write" in sys.argv[1:])
    for line in problems:
        print(line)
    sys.exit(1 if problems and "--write" not in sys.argv[1:] else 0)
