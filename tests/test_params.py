import re

import pytest

from dctsim.ground.errors import ParamError
from dctsim.plant import load_params
from dctsim.plant.params import CLUTCH_FILES, SCHEMA


def test_embedded_sets_load_with_si_units(wet, dry):
    assert wet.clutch_wet == 1.0 and dry.clutch_wet == 0.0
    assert wet.cone_radius == pytest.approx(0.0475)
    assert wet.supply_pressure == pytest.approx(18.91e5)
    assert dry.drag_clutch_viscous == 0.0
    assert wet.tool_stiffness == 825 and dry.tool_stiffness == 1000


def test_every_schema_key_is_in_both_files():
    import tomllib

    for path in CLUTCH_FILES.values():
        doc = tomllib.loads(path.read_text())
        keys = {f"{s}.{k}" for s, body in doc.items() for k in body}
        assert keys == {f.key for f in SCHEMA}


def test_the_dry_set_is_the_wet_set_less_the_clutch_pack(wet, dry):
    """SEED §4.3: the dry model is eq. 7 without T_CL (8–10 N·m less drag), and Table 1 gives each its tool;
    nothing else may differ, so a calibration cannot give the dry gearbox drags of its own."""
    own = {
        "drag_clutch_viscous",
        "clutch_drag_coefficient",
        "clutch_wet",
        "tool_stiffness",
        "tool_inertia_final",
    }
    differ = {name for name in wet._fields if getattr(wet, name) != getattr(dry, name)}
    assert differ == own


def test_override(wet):
    p = load_params(clutch="wet", overrides={"hydraulics.supply_bar": 15, "ring.unblocking": "B"})
    assert p.supply_pressure == pytest.approx(15e5) and p.unblocking_option == 1.0


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("nope.key", 1, "unknown key"),
        ("cone.angle_deg", 0, "plausible range"),
        ("cone.count", 1.5, "whole number"),
        ("ring.unblocking", "C", "must be one of"),
        ("excitation.fitted", 3, 'true, false or "auto"'),
        ("excitation.fitted", "sometimes", 'true, false or "auto"'),
        ("hydraulics.supply_bar", "high", "must be a number"),
    ],
)
def test_bad_override_names_key(key, value, message):
    with pytest.raises(ParamError, match=message) as err:
        load_params(clutch="wet", overrides={key: value})
    assert key in str(err.value)


@pytest.mark.parametrize(
    "text, value",
    [
        ("hydraulics.supply_bar=15", 15),
        ("numerics.step_us=0.5", 0.5),
        ("ring.unblocking=B", "B"),
        ('ring.unblocking="B"', "B"),
        ("excitation.fitted=false", False),
        ("excitation.fitted=auto", "auto"),
        ("cone.friction_dynamic=1e-1", 0.1),
    ],
)
def test_set_is_parsed_once_on_the_command_line_into_typed_values(text, value):
    from dctsim.scenarios.cli.common import assignments

    key = text.split("=")[0]
    parsed = assignments([text], "--set")
    assert parsed == {key: value} and type(parsed[key]) is type(value)


def test_a_set_without_a_value_is_a_usage_error():
    from dctsim.ground.errors import UserError
    from dctsim.scenarios.cli.common import assignments

    with pytest.raises(UserError, match=r"--set hydraulics\.supply_bar: expected KEY=VALUE"):
        assignments(["hydraulics.supply_bar"], "--set")


def test_a_tool_too_stiff_for_the_step_is_refused_and_a_finer_step_takes_it():
    stiff = {"excitation.stiffness_Nm_per_rad": 1e6, "excitation.inertia_initial_kg_m2": 1e-7}  # ≈ 0.5 MHz
    with pytest.raises(ParamError, match=r"swings at .* Hz, too fast for numerics.step_us = 5 .*ω·dt < 0.5"):
        load_params(clutch="wet", overrides=stiff)
    assert load_params(
        clutch="wet", overrides={**stiff, "numerics.step_us": 0.05, "numerics.trace_interval_us": 1}
    )
    load_params(clutch="wet", overrides={**stiff, "excitation.fitted": False})  # no tool, nothing to resolve


def test_bad_files_name_the_file(tmp_path):
    base = CLUTCH_FILES["wet"].read_text()
    cases = {
        "syntax.toml": base + "\n[cone\n",
        "unknown.toml": base + "\n[extra]\nthing = 1\n",
        "wrongtype.toml": base.replace("mean_radius_mm = 47.5", 'mean_radius_mm = "big"'),
        "order.toml": re.sub(r"(?m)^hub_contact_mm = [0-9.]+", "hub_contact_mm = 2.0", base),
        "missing.toml": base.replace("mass_kg = 1.0", ""),
    }
    for name, text in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ParamError, match=name):
            load_params(path)
    with pytest.raises(ParamError, match="not found"):
        load_params(tmp_path / "absent.toml")


def test_dry_clutch_cannot_have_clutch_pack_drag():
    with pytest.raises(ParamError, match="dry clutch"):
        load_params(clutch="dry", overrides={"drag.clutch_viscous_Nms_per_rad": 0.05})


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_the_tcu_positions_follow_the_gearbox_geometry(clutch):
    """The TCU's calibrated positions are the plant's geometry as the TCU senses it (docs/calibration.md): a
    refit of X_C or the travel must move them too, or the override arms in the wrong place."""
    from dctsim.ecu import load_calibration

    p, cal = load_params(clutch=clutch), load_calibration()
    x_c, full, chamfer = p.hub_contact * 1e3, p.full_travel * 1e3, p.hub_chamfer_length * 1e3
    assert cal.hub_zone_mm == pytest.approx(x_c + 0.1, abs=1e-9)  # past the chamfer tips: not tip-on-tip
    assert cal.excitation_trigger_mm == pytest.approx(x_c - 0.1, abs=1e-9)  # just before the hub chamfers
    assert cal.engaged_mm == pytest.approx(full - 0.2, abs=1e-9)  # short of full travel
    # and the order the strategies rely on: the zone lies on the chamfers, "engaged" is past them
    assert x_c < cal.hub_zone_mm < x_c + chamfer < cal.engaged_mm < full
    assert p.cone_contact * 1e3 < cal.disengage_release_mm < x_c  # released before the hub, behind the cone
    assert cal.position_min_mm < -full and full < cal.position_max_mm  # the end stops are plausible positions


@pytest.mark.parametrize("clutch", ["wet", "dry"])
def test_the_shipped_sets_fit_the_tool_for_the_excitation_trigger_strategy_only(clutch):
    from dctsim.ecu import STRATEGIES
    from dctsim.plant.params import TOOL_STRATEGY, fit_tool_for

    p = load_params(clutch=clutch)
    assert p.tool_fitted == 2.0 and TOOL_STRATEGY in STRATEGIES  # "auto"
    assert {s: fit_tool_for(p, s).tool_fitted for s in STRATEGIES} == {
        "open-loop": 0.0,
        "sleeve-override": 0.0,
        "excitation-trigger": 1.0,
    }
    for forced in (True, False):  # a set that says true or false keeps it, whatever the strategy
        q = load_params(clutch=clutch, overrides={"excitation.fitted": forced})
        assert {fit_tool_for(q, s).tool_fitted for s in STRATEGIES} == {float(forced)}


@pytest.mark.parametrize("strategy", ["open-loop", "sleeve-override"])
def test_open_loop_and_override_runs_are_the_same_with_or_without_the_tools_parameters(strategy):
    """The mechanism without the tool (paper §2): removing the tool, or giving it any other parameters,
    changes nothing of an open-loop or override engagement; fitting it on purpose does."""
    from dctsim.scenarios.run.batch import run_engagement

    def run(**overrides):
        p = load_params(clutch="wet", overrides={"hydraulics.override_inputs": "ideal-valve", **overrides})
        r = run_engagement(p, "down", 0.75, strategy)
        return r.duration_ms, r.overrides, r.phases

    shipped = run()
    assert run(**{"excitation.fitted": False}) == shipped
    other_tool = {"excitation.stiffness_Nm_per_rad": 300.0, "excitation.inertia_final_kg_m2": 0.5}
    assert run(**other_tool) == shipped
    assert run(**{"excitation.fitted": True})[0] != shipped[0]  # a tool fitted on purpose is there


#: what the shipped fit fits (benchmarks/calibrate_table3.py's RANGES) and what moves with it
FITTED = {
    "hydraulics.supply_bar",
    "hydraulics.solenoid_time_constant_ms",
    "hydraulics.orifice_active_mm",
    "speeds.downshift_engaged_ratio",
    "drag.clutch_viscous_Nms_per_rad",
    "sleeve.hub_contact_mm",
    "chamfer.count",
}
TIED = {"hydraulics.orifice_idle_mm", "sleeve.full_travel_mm"}
TAG = re.compile(r"\[(SEED|EST|CALIB|CODE|PAGE)\b")


def _file_tags(path) -> dict[str, str]:
    """key → the tag its comment carries in a parameter file."""
    tags, section = {}, ""
    for line in path.read_text().splitlines():
        if m := re.match(r"^\[(\w+)\]", line):
            section = m.group(1)
        elif (m := re.match(r"^(\w+)\s*=[^#]*#(.*)$", line)) and (tag := TAG.search(m.group(2))):
            tags[f"{section}.{m.group(1)}"] = tag.group(1)
    return tags


def test_the_calib_tags_say_exactly_what_the_fit_fitted():
    """[CALIB] on a key in the parameter files and in docs/parameters.md means the open-loop fit fitted it
    (or it moves with a fitted one); every other tagged key says where it comes from instead."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).parents[1]
    spec = importlib.util.spec_from_file_location(
        "calibrate_table3", root / "benchmarks" / "calibrate_table3.py"
    )
    assert spec is not None and spec.loader is not None
    fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fit)

    assert {k.split(":")[-1] for k in fit.RANGES} == FITTED
    docs = {}
    for line in (root / "docs" / "parameters.md").read_text().splitlines():
        if (m := re.match(r"^\| `([\w.]+)` \|.*\|([^|]*)\|$", line)) and (tag := TAG.search(m.group(2))):
            docs[m.group(1)] = tag.group(1)
    for clutch, path in CLUTCH_FILES.items():
        tags = _file_tags(path)
        calib = {k for k, t in tags.items() if t == "CALIB"}
        expected = FITTED | TIED if clutch == "wet" else (FITTED | TIED) - {"drag.clutch_viscous_Nms_per_rad"}
        assert calib == expected, (clutch, calib ^ expected)
        for key, tag in tags.items():
            assert docs.get(key, tag) == tag, (key, tag, docs.get(key))
    assert {k for k, t in docs.items() if t == "CALIB"} == FITTED | TIED


def test_the_table3_fit_is_an_alternative_set_that_says_it_contradicts_the_paper():
    """The freed-drag fit loads as a pair of files, each header saying it contradicts §4.3 and is not the
    default; it differs from the shipped set in the fitted values only, the clutch-pack drag below 8 N·m."""
    from dctsim.plant.params import PARAM_SETS

    fit = PARAM_SETS["table3-fit"]
    for clutch in ("wet", "dry"):
        header = fit[clutch].read_text().split("\n\n", 1)[0]
        assert "CONTRADICTS THE PAPER'S §4.3" in header and "never the default" in header
        shipped, alt = load_params(clutch=clutch), load_params(fit[clutch])
        assert alt == load_params(fit[clutch])
        names = {f.key: f.attr for f in SCHEMA}
        moved = {k for k in names if getattr(shipped, names[k]) != getattr(alt, names[k])}
        assert moved <= FITTED | TIED | {"hydraulics.solenoid_release_time_constant_ms"}
    wet, alt = load_params(clutch="wet"), load_params(fit["wet"])
    assert alt.drag_clutch_viscous < 0.5 * wet.drag_clutch_viscous  # ≈ 3.6 N·m against the paper's 8–10


def test_table3_runs_on_the_alternative_set_and_refuses_a_single_params_file():
    from dctsim.scenarios.cli import main
    from dctsim.scenarios.studies.table3 import run_table3, summary

    rows = run_table3(param_set="table3-fit")
    s = summary(rows)
    assert s["open_loop_worst_error_percent"] <= 2.7 and s["open_loop_wet_minus_dry_rms_ms"] < 2.0
    assert summary(run_table3())["open_loop_wet_minus_dry_rms_ms"] > 4.0  # the paper's drag: ≈ 4.7 ms
    # one file cannot hold both clutches: said in one line, exit 2 (it was taken and ignored)
    assert main(["table3", "--params", str(CLUTCH_FILES["wet"]), "--quiet"]) == 2


def test_the_oil_temperature_scales_the_cone_film_and_the_clutch_pack_drag_by_the_documented_law():
    """ASTM D341's Walther law through the fluid's ν at 40 and 100 °C; the cones' film ∝ μ, the open pack's
    drag ∝ μⁿ (n = 0.42: ×7.5 from 90 to −20 °C, of the 5–10× production boxes show); at the reference
    temperature the shipped values exactly."""
    from dctsim.plant.params import kinematic_viscosity

    assert kinematic_viscosity(40, 34, 7) == pytest.approx(34, rel=1e-12)
    assert kinematic_viscosity(100, 34, 7) == pytest.approx(7, rel=1e-12)
    warm = load_params(clutch="wet")
    assert (warm.film_viscosity, warm.clutch_drag_coefficient) == (
        warm.oil_viscosity,
        warm.drag_clutch_viscous,
    )
    at = {t: load_params(clutch="wet", overrides={"oil.temperature_C": t}) for t in (-20, 0, 20, 45, 90)}
    films = [at[t].film_viscosity for t in sorted(at)]
    assert films == sorted(films, reverse=True)  # thicker when colder
    nu = {t: kinematic_viscosity(t, 34, 7) for t in at}
    for t, p in at.items():
        ratio = nu[t] / kinematic_viscosity(75, 34, 7)
        assert p.film_viscosity == pytest.approx(warm.oil_viscosity * ratio, rel=1e-12)
        assert p.clutch_drag_coefficient == pytest.approx(warm.drag_clutch_viscous * ratio**0.42, rel=1e-12)
    assert at[-20].clutch_drag_coefficient / at[90].clutch_drag_coefficient == pytest.approx(7.5, rel=0.02)
    assert load_params(clutch="dry", overrides={"oil.temperature_C": -20}).clutch_drag_coefficient == 0.0
    with pytest.raises(ParamError, match="below the 40 °C value"):
        load_params(clutch="wet", overrides={"oil.kinematic_viscosity_100C_mm2_s": 40})
