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


def test_the_numba_cache_is_dropped_when_a_plant_source_changes(tmp_path):
    from plant._jit import drop_stale_cache

    (tmp_path / "a.py").write_text("x = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "a.f-1.py311.nbi").write_text("old")
    drop_stale_cache(tmp_path)  # no stamp yet: whatever is cached may be stale
    assert not (cache / "a.f-1.py311.nbi").exists() and (cache / "numba-sources.sha256").exists()
    (cache / "a.f-1.py311.nbc").write_text("fresh")
    drop_stale_cache(tmp_path)  # sources unchanged: kept
    assert (cache / "a.f-1.py311.nbc").exists()
    (tmp_path / "a.py").write_text("x = 2\n")
    drop_stale_cache(tmp_path)  # a source changed: dropped
    assert not (cache / "a.f-1.py311.nbc").exists()
