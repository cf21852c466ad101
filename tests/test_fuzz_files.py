"""Property: a user's input file, however mangled, ends in success or a one-line error of dctsim's own
(a UserError: the command line prints it and exits 2) — never another exception, never a hang. Each example
is a shipped file with a few random edits: a line dropped, repeated or cut, a value replaced by any TOML
value (strings, huge or non-finite numbers, booleans, arrays, tables), a key added, the text cut anywhere,
deep nesting. Bounded: a fixed number of examples per kind, each loaded in-process."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dctsim.dbc import Codec
from dctsim.ecu import load_calibration
from dctsim.ground.errors import UserError
from dctsim.plant.params import load_params
from dctsim.scenarios.format import load_scenario
from dctsim.scenarios.nodes.assembly import build_nodes
from dctsim.scenarios.studies.sweep.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {
    "scenario": ROOT / "scenarios" / "files" / "faults" / "sleeve_frames_dropped.toml",
    "sequence": next((ROOT / "scenarios" / "files" / "sequences").glob("*.toml")),
    "params": ROOT / "plant" / "params" / "wet_4th.toml",
    "calibration": ROOT / "ecu" / "calibration.toml",
    "sweep": ROOT / "scenarios" / "files" / "sweeps" / "monte_carlo_wet_up.toml",
    "drive": ROOT / "scenarios" / "files" / "drive" / "kick-down.toml",
}
CODEC = Codec()

toml_values = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda x: (
            "nan" if math.isnan(x) else ("inf" if x == math.inf else "-inf" if x == -math.inf else repr(x))
        )
    ),
    st.sampled_from(
        [
            "true",
            "false",
            '""',
            '"wet"',
            '"sparkle"',
            "[]",
            "[1, 2]",
            "{}",
            "{a = 1}",
            '"../../x"',
            '"/dev/zero"',
            "1979-05-27",
            '"' + "x" * 300 + '"',
            "[" * 50 + "]" * 50,
        ]
    ),
    st.text(max_size=20).map(lambda t: '"' + t.replace("\\\\", "").replace('"', "") + '"'),
)


@st.composite
def mangled(draw, text: str) -> str:
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        edit = draw(st.sampled_from(["drop", "repeat", "value", "key", "cut_line", "cut_text", "nest"]))
        if edit == "drop":
            del lines[i]
        elif edit == "repeat":
            lines.insert(i, lines[i])
        elif edit == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(toml_values)}"
        elif edit == "key":
            name = draw(st.from_regex(r"[a-z_]{1,12}", fullmatch=True))
            lines.insert(i, f"{name} = {draw(toml_values)}")
        elif edit == "cut_line":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        elif edit == "cut_text":
            lines = lines[:i]
        elif edit == "nest":
            depth = draw(st.sampled_from([10, 3000]))
            lines.insert(i, "deep = " + "[" * depth + "]" * depth)
    return "\n".join(lines) + "\n"


def _load(kind: str, path: Path) -> None:
    if kind in ("scenario", "sequence", "drive"):
        scenario = load_scenario(path)
        build_nodes(scenario, CODEC)  # the parameter and calibration choices it makes are checked too
    elif kind == "params":
        load_params(path)
    elif kind == "calibration":
        load_calibration(path)
    else:
        load_spec(path)


@pytest.mark.parametrize("kind", sorted(SHIPPED))
def test_a_mangled_input_file_loads_or_fails_in_one_line(kind, tmp_path_factory):
    original = SHIPPED[kind].read_text()
    folder = tmp_path_factory.mktemp(kind)

    @settings(
        max_examples=120,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )
    @given(text=mangled(original))
    def check(text):
        path = folder / SHIPPED[kind].name
        path.write_text(text)
        try:
            _load(kind, path)
        except UserError as exc:
            message = str(exc)
            assert message and "\n" not in message, message

    check()
