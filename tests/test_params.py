import re

import pytest

from plant import ParamError, load_params
from plant.params import CLUTCH_FILES, SCHEMA


def test_embedded_sets_load_with_si_units(wet, dry):
    assert wet.clutch_wet == 1.0 and dry.clutch_wet == 0.0
    assert wet.cone_radius == pytest.approx(0.0475)
    assert wet.supply_pressure == pytest.approx(18.27e5)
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
    own = {"drag_clutch_viscous", "clutch_wet", "tool_stiffness", "tool_inertia_final"}
    differ = {name for name in wet._fields if getattr(wet, name) != getattr(dry, name)}
    assert differ == own

def test_override(wet):
    p = load_params(clutch="wet", overrides=["hydraulics.supply_bar=15", "ring.unblocking=B"])
    assert p.supply_pressure == pytest.approx(15e5) and p.unblocking_option == 1.0


@pytest.mark.parametrize("text, message", [
    ("nope.key=1", "unknown key"),
    ("cone.angle_deg=0", "plausible range"),
    ("cone.count=1.5", "whole number"),
    ("ring.unblocking=C", "must be one of"),
    ("excitation.fitted=3", "true or false"),
    ("hydraulics.supply_bar", "section.key=value"),
])
def test_bad_override_names_key(text, message):
    with pytest.raises(ParamError, match=message):
        load_params(clutch="wet", overrides=[text])


def test_a_tool_too_stiff_for_the_step_is_refused_and_a_finer_step_takes_it():
    stiff = ["excitation.stiffness_Nm_per_rad=1e6", "excitation.inertia_initial_kg_m2=1e-7"]  # ≈ 0.5 MHz
    with pytest.raises(ParamError, match=r"swings at .* Hz, too fast for numerics.step_us = 5 .*ω·dt < 0.5"):
        load_params(clutch="wet", overrides=stiff)
    assert load_params(clutch="wet", overrides=stiff + ["numerics.step_us=0.05", "numerics.trace_interval_us=1"])
    load_params(clutch="wet", overrides=stiff + ["excitation.fitted=false"])  # no tool, nothing to resolve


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
        load_params(clutch="dry", overrides=["drag.clutch_viscous_Nms_per_rad=0.05"])
