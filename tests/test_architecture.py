"""The house rules, checked on the source: which room may import which, no private names across modules, one
namespace, modules of a readable size (docs/design.md, "Layout")."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folder → its package in the installed namespace (pyproject.toml's package-dir)
FOLDERS = {
    "dctsim": "dctsim",
    "dbc": "dctsim.dbc",
    "plant": "dctsim.plant",
    "ecu": "dctsim.ecu",
    "scenarios": "dctsim.scenarios",
}
SCENARIO_ROOMS = ("format", "nodes", "results", "wirings", "replay", "studies", "reports", "cli")
LOWER = {"dctsim.ground", "dctsim.dbc"}
#: room → the rooms it may import (besides itself); everything else is a layering error
ALLOWED = {
    "dctsim.ground": set(),
    "dctsim.dbc": {"dctsim.ground"},
    "dctsim.plant": LOWER,
    "dctsim.ecu": LOWER,
    "dctsim.scenarios.format": LOWER | {"dctsim.ecu"},
    "dctsim.scenarios.nodes": LOWER | {"dctsim.plant", "dctsim.ecu", "dctsim.scenarios.format"},
    "dctsim.scenarios.results": LOWER
    | {"dctsim.plant", "dctsim.ecu", "dctsim.scenarios.format", "dctsim.scenarios.nodes"},
    "dctsim.scenarios.wirings": LOWER
    | {
        "dctsim.plant",
        "dctsim.ecu",
        "dctsim.scenarios.format",
        "dctsim.scenarios.nodes",
        "dctsim.scenarios.results",
    },
    "dctsim.scenarios.replay": LOWER
    | {
        "dctsim.scenarios.format",
        "dctsim.scenarios.nodes",
        "dctsim.scenarios.results",
        "dctsim.scenarios.wirings",
    },
    "dctsim.scenarios.studies": LOWER
    | {
        "dctsim.plant",
        "dctsim.ecu",
        "dctsim.scenarios.format",
        "dctsim.scenarios.nodes",
        "dctsim.scenarios.results",
        "dctsim.scenarios.wirings",
    },
    "dctsim.scenarios.reports": LOWER
    | {
        "dctsim.plant",
        "dctsim.ecu",
        "dctsim.scenarios.format",
        "dctsim.scenarios.results",
        "dctsim.scenarios.wirings",
        "dctsim.scenarios.studies",
        "dctsim.scenarios.replay",
    },
}
MAX_LINES = 400


def _modules():
    """(path, dotted module name) of every source module of the package."""
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            yield path, ".".join([package, *parts])


def _room(module: str) -> str:
    """The room a dctsim module belongs to (its entry in ALLOWED, or the API / the CLI)."""
    parts = module.split(".")
    if parts[:2] == ["dctsim", "scenarios"] and len(parts) > 2 and parts[2] in SCENARIO_ROOMS:
        return ".".join(parts[:3])
    if parts[:2] == ["dctsim", "scenarios"]:
        return "dctsim.scenarios"
    if len(parts) > 1 and parts[1] in ("dbc", "plant", "ecu", "ground"):
        return ".".join(parts[:2])
    return "dctsim"  # the public API (dctsim/__init__, api, __main__)


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            yield node, node.module or "", [a.name for a in node.names]


MODULES = list(_modules())


def test_every_module_is_found_and_every_scenarios_module_is_in_a_room():
    names = {m for _, m in MODULES}
    assert {
        "dctsim.dbc.codec",
        "dctsim.plant.dynamics",
        "dctsim.ecu.single.tcu",
        "dctsim.scenarios.run.runner",
        "dctsim.scenarios.cli",
    } <= names
    loose = [m for m in names if _room(m) == "dctsim.scenarios" and m != "dctsim.scenarios"]
    assert not loose, f"modules of scenarios/ outside its rooms: {loose}"


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_imports_follow_the_layering(path, module):
    room = _room(module)
    allowed = ALLOWED.get(room)
    problems = []
    for node, target, _names in _imports(path):
        if isinstance(node, ast.ImportFrom) and node.level:
            problems.append(f"relative import (line {node.lineno}): import by the dctsim.* name")
            continue
        top = target.split(".")[0]
        if top in ("dbc", "plant", "ecu", "scenarios"):
            problems.append(f"{target} (line {node.lineno}): import it as dctsim.{target}")
        if not target.startswith("dctsim") or allowed is None:
            continue
        other = _room(target)
        if other != room and other not in allowed:
            problems.append(f"{room} may not import {target} (line {node.lineno})")
    assert not problems, problems


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_no_private_name_is_used_across_modules(path, module):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    modules = set()  # names bound to imported modules here
    problems = []
    for node, target, names in _imports(path):
        if names is None:
            modules.update(a.asname or a.name.split(".")[0] for a in node.names)
        else:
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    problems.append(f"from {target} import {alias.name} (line {node.lineno})")
                if target.startswith("dctsim") and f"{target}.{alias.name}" in {m for _, m in MODULES}:
                    modules.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in modules
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            problems.append(f"{node.value.id}.{node.attr} (line {node.lineno})")
    assert not problems, problems


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_modules_are_of_a_readable_size(path, module):
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{module}: {lines} lines (split it by concern)"


def _loaded_after(code: str) -> set[str]:
    script = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_importing_the_ecu_loads_no_plant_module_at_run_time():
    loaded = _loaded_after("import dctsim.ecu, dctsim.ecu.single.tcu, dctsim.ecu.single.node")
    assert not any(m.startswith("dctsim.plant") for m in loaded)


def test_importing_the_plant_loads_no_ecu_module_at_run_time():
    loaded = _loaded_after("import dctsim.plant, dctsim.plant.single.node, dctsim.plant.single.io")
    assert not any(m.startswith("dctsim.ecu") for m in loaded)


def test_import_dctsim_is_cheap_and_its_api_loads_on_use():
    loaded = _loaded_after("import dctsim")
    assert not any(m.startswith(("dctsim.plant", "dctsim.scenarios", "numba", "matplotlib")) for m in loaded)
    loaded = _loaded_after("import dctsim\ndctsim.Codec")
    assert "dctsim.dbc.codec" in loaded and not any(m.startswith("dctsim.plant") for m in loaded)


def test_the_numba_cache_is_dropped_when_a_plant_source_changes(tmp_path):
    from dctsim.plant.jit import drop_stale_cache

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


def _attributes_set_outside_init(tree: ast.Module):
    """(class, attribute, line) for every ``self.x = …`` outside ``__init__`` of an attribute that neither
    ``__init__`` nor the class body declares."""
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        declared = {
            t.id
            for n in cls.body
            if isinstance(n, (ast.Assign, ast.AnnAssign))
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
            if isinstance(t, ast.Name)
        }
        methods = [n for n in cls.body if isinstance(n, ast.FunctionDef)]
        declared |= {n.name for n in methods}  # properties and methods
        in_init, elsewhere = set(), []
        for method in methods:
            for node in ast.walk(method):
                targets = (
                    node.targets
                    if isinstance(node, ast.Assign)
                    else [node.target]
                    if isinstance(node, (ast.AnnAssign, ast.AugAssign))
                    else []
                )
                for t in targets:
                    for leaf in t.elts if isinstance(t, ast.Tuple) else [t]:
                        if (
                            isinstance(leaf, ast.Attribute)
                            and isinstance(leaf.value, ast.Name)
                            and leaf.value.id == "self"
                        ):
                            if method.name == "__init__":
                                in_init.add(leaf.attr)
                            else:
                                elsewhere.append((leaf.attr, node.lineno))
        for attr, line in elsewhere:
            if attr not in in_init and attr not in declared:
                yield cls.name, attr, line


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_no_attribute_is_first_created_outside_init(path, module):
    found = list(_attributes_set_outside_init(ast.parse(path.read_text(encoding="utf-8"))))
    assert not found, [f"{c}.{a} (line {n})" for c, a, n in found]
