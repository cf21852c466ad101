"""ecu must not import plant, nor plant import ecu (DESIGN.md dependency rule)."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imported_top_levels(package: str) -> set[str]:
    names = set()
    for path in (ROOT / package).rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return names


def test_ecu_does_not_import_plant_in_source():
    assert "plant" not in _imported_top_levels("ecu")


def test_plant_does_not_import_ecu_in_source():
    assert "ecu" not in _imported_top_levels("plant")


def test_dbc_imports_neither():
    assert not {"plant", "ecu", "scenarios"} & _imported_top_levels("dbc")


def test_importing_ecu_loads_no_plant_module_at_run_time():
    code = "import sys, ecu, ecu.tcu; print(any(m == 'plant' or m.startswith('plant.') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_importing_plant_loads_no_ecu_module_at_run_time():
    code = "import sys, plant, plant.io; print(any(m == 'ecu' or m.startswith('ecu.') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
