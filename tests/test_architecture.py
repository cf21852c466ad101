"""The house rules, checked on the source (docs/design.md, "Who may import whom"): which room may import
which (the order of the rooms and of their sub-rooms), no import cycle anywhere (imports inside functions
included), no private attribute of another object or module used across modules, every exception the
package raises a ``DctsimError``, one namespace, modules and folders of a readable size. Each checker is
also shown to catch what it is for, on planted source."""

from __future__ import annotations

import ast
import builtins
import importlib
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
#: the rooms of scenarios/, lowest first
SCENARIO_ROOMS = (
    "format",
    "nodes",
    "results",
    "transport",
    "process",
    "run",
    "rig",
    "replay",
    "studies",
    "reports",
    "cli",
)
#: the sub-rooms of plant/ and ecu/: the shared code, then each configuration's (neither imports the other)
SUB_ROOMS = {
    "dctsim.plant": ("physics", "single", "gearbox"),
    "dctsim.ecu": ("diag", "single", "gearbox"),
}
GROUND = {"dctsim.ground"}
BUS = GROUND | {"dctsim.dbc"}
DOMAIN = BUS | {"dctsim.plant", "dctsim.ecu"}
S = "dctsim.scenarios."
#: room → the rooms it may import (besides itself); everything else is a layering error
ALLOWED = {
    "dctsim.ground": set(),
    "dctsim.dbc": GROUND,
    "dctsim.plant": BUS,
    "dctsim.ecu": BUS,
    S + "format": BUS | {"dctsim.ecu"},
    S + "nodes": DOMAIN | {S + "format"},
    S + "results": DOMAIN | {S + "format", S + "nodes"},
    S + "transport": GROUND,
    S + "process": BUS | {S + r for r in ("format", "nodes", "results", "transport")},
    S + "run": DOMAIN | {S + r for r in ("format", "nodes", "results", "transport", "process")},
    S + "rig": DOMAIN | {S + r for r in ("format", "nodes", "results", "transport", "process", "run")},
    S + "replay": BUS | {S + r for r in ("format", "nodes", "results", "transport", "process", "run")},
    S + "studies": DOMAIN | {S + r for r in ("format", "nodes", "results", "transport", "run")},
    S + "reports": DOMAIN | {S + r for r in ("format", "results", "run", "studies", "replay")},
}
#: sub-room → the sub-rooms of its package it may import (the shared code is open to all)
SUB_ALLOWED = {
    "dctsim.plant.physics": set(),
    "dctsim.plant.single": {"dctsim.plant.physics"},
    "dctsim.plant.gearbox": {"dctsim.plant.physics"},
    "dctsim.ecu.diag": set(),
    "dctsim.ecu.single": {"dctsim.ecu.diag"},
    "dctsim.ecu.gearbox": {"dctsim.ecu.diag"},
    # the shared code of a package (its package __init__ re-exports as it likes)
    "dctsim.plant": {"dctsim.plant.physics"},
    "dctsim.ecu": set(),
}
#: modules that must not import a room they would otherwise be allowed: the vehicle is not the TCU
FORBIDDEN = {"dctsim.scenarios.nodes.vehicle": {"dctsim.ecu"}}
MAX_LINES = 400
MAX_MODULES = 12  # in one folder, its __init__ not counted
#: exceptions raised on purpose that are not DctsimErrors, and why
NOT_ERRORS = {
    "Negative": "a UDS negative response: the server that raises it answers it on the bus",
    "ProtocolError": "a client that speaks something else: the server that raises it drops that client",
    "AttributeError": "the protocol of __getattr__ (a missing attribute of a lazy module or a wrapper)",
    "SystemExit": "argparse's usage error, one line and exit 2, as every command's",
    "WebsocketClosed": "python-can-remote's signal of a closed socket, raised in its client's own reading "
    "(the bus turns it into can.CanOperationError)",
    "LayoutError": "the package contradicting itself at import: a broken installation, not a run",
}
#: names of namedtuples' own API (public despite the underscore)
NAMEDTUPLE_API = {"_replace", "_asdict", "_fields", "_make"}


def _modules():
    """(path, dotted module name) of every source module of the package."""
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "files" in path.relative_to(ROOT / folder).parts:
                continue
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
    return "dctsim"  # the public API (dctsim/__init__, api, __main__, pytest_plugin)


def _sub_room(module: str) -> str | None:
    parts = module.split(".")
    package = ".".join(parts[:2])
    if package in SUB_ROOMS and len(parts) > 2 and parts[2] in SUB_ROOMS[package]:
        return ".".join(parts[:3])
    return None


def _imports(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            yield node, node.module or "", [a.name for a in node.names]


MODULES = list(_modules())
NAMES = {m for _, m in MODULES}
TREES = {m: ast.parse(p.read_text(encoding="utf-8")) for p, m in MODULES}


def layering_problems(module: str, tree: ast.AST) -> list[str]:
    room, sub = _room(module), _sub_room(module)
    allowed = ALLOWED.get(room)
    problems = []
    for node, target, _names in _imports(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            problems.append(f"relative import (line {node.lineno}): import by the dctsim.* name")
            continue
        top = target.split(".")[0]
        if top in ("dbc", "plant", "ecu", "scenarios"):
            problems.append(f"{target} (line {node.lineno}): import it as dctsim.{target}")
        if not target.startswith("dctsim"):
            continue
        for forbidden in FORBIDDEN.get(module, ()):
            if target == forbidden or target.startswith(forbidden + "."):
                problems.append(f"{module} may never import {target} (line {node.lineno})")
        other = _room(target)
        if allowed is not None and other != room and other not in allowed:
            problems.append(f"{room} may not import {target} (line {node.lineno})")
        other_sub = _sub_room(target)
        inside = other == room and other_sub is not None and other_sub != sub
        if inside and module != room and other_sub not in SUB_ALLOWED.get(sub or room, set()):
            problems.append(f"{sub or room} may not import {target} (line {node.lineno})")
    return problems


def import_graph(trees: dict[str, ast.AST], names: set[str]) -> dict[str, set[str]]:
    """Module → the package modules it imports, anywhere in it (a function's lazy import too); ``from p
    import m`` of a module ``p.m`` counts as importing ``p.m``. A package's ``__init__`` is its name."""
    graph: dict[str, set[str]] = {m: set() for m in trees}
    for module, tree in trees.items():
        for _node, target, imported in _imports(tree):
            if target not in names:
                continue
            graph[module].add(target)
            for name in imported or ():
                if f"{target}.{name}" in names:
                    graph[module].add(f"{target}.{name}")
    for module in graph:
        graph[module].discard(module)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each an import cycle. A
    package importing its own submodule (its ``__init__`` re-exporting) is not one: the submodule never
    needs the package's names."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def edges(m: str) -> set[str]:
        return {t for t in graph.get(m, ()) if not (t.startswith(m + ".") or m.startswith(t + "."))}

    def visit(m: str) -> None:
        index[m] = low[m] = len(index)
        stack.append(m)
        on.add(m)
        for t in edges(m):
            if t not in index:
                visit(t)
                low[m] = min(low[m], low[t])
            elif t in on:
                low[m] = min(low[m], index[t])
        if low[m] == index[m]:
            component = []
            while True:
                t = stack.pop()
                on.discard(t)
                component.append(t)
                if t == m:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for m in graph:
        if m not in index:
            visit(m)
    return found


def private_problems(tree: ast.AST, module_names: set[str]) -> list[str]:
    """Private names of another module or object used here: ``from m import _x``, ``m._x`` of a dctsim
    module, and ``obj._x`` of anything but ``self``/``cls`` that this module does not define itself (an
    attribute or method named ``_x`` of one of its classes, or a module-level ``_x``)."""
    defined: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self":
            if isinstance(node.ctx, ast.Store):
                defined.add(node.attr)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            defined.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            defined.update(t.id for t in targets if isinstance(t, ast.Name))
    modules: set[str] = set()  # names bound to imported dctsim modules here
    problems = []
    for node, target, names in _imports(tree):
        if names is None:
            modules.update(
                a.asname or a.name.split(".")[0] for a in node.names if a.name.startswith("dctsim")
            )
        else:
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    problems.append(f"from {target} import {alias.name} (line {node.lineno})")
                if target.startswith("dctsim") and f"{target}.{alias.name}" in module_names:
                    modules.add(alias.asname or alias.name)
    others = set()  # names bound to other (third-party, standard library) modules: their API is theirs
    for node, target, _names in _imports(tree):
        if not target.startswith("dctsim"):
            others.update(a.asname or a.name.split(".")[0] for a in node.names)
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_") or node.attr.startswith("__"):
            continue
        value = node.value
        if isinstance(value, ast.Name) and value.id in modules:
            problems.append(f"{value.id}.{node.attr} (line {node.lineno})")
        elif (
            (isinstance(value, ast.Name) and value.id in ("self", "cls"))
            or node.attr in NAMEDTUPLE_API
            or (isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id == "super")
            or (isinstance(value, ast.Name) and value.id in others)
        ):
            continue
        elif node.attr not in defined:
            problems.append(
                f"{ast.unparse(value)}.{node.attr} (line {node.lineno}): another object's private"
            )
    return problems


def raise_problems(tree: ast.AST, resolve) -> list[str]:
    """``raise X(…)`` / ``raise X`` of anything but a DctsimError (or an exception listed in NOT_ERRORS);
    ``resolve(name)`` gives the class a name means in the module, or None (a variable: a re-raise)."""
    from dctsim import DctsimError

    problems = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Raise) or node.exc is None:
            continue
        exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
        if not isinstance(exc, ast.Name | ast.Attribute):
            continue
        name = exc.id if isinstance(exc, ast.Name) else exc.attr
        cls = resolve(name)
        if not (isinstance(cls, type) and issubclass(cls, BaseException)):
            continue  # a variable (a caught exception raised again)
        if issubclass(cls, DctsimError) or name in NOT_ERRORS:
            continue
        problems.append(f"raise {name} (line {node.lineno}): raise a DctsimError")
    return problems


def _resolver(module: str):
    if module.endswith("__main__"):  # importing it runs the command line
        return lambda name: getattr(builtins, name, None)
    mod = importlib.import_module(module)
    return lambda name: getattr(mod, name, getattr(builtins, name, None))


# -- the rules, on the package ---------------------------------------------------------------------------
def test_every_module_is_found_and_every_scenarios_module_is_in_a_room():
    assert {
        "dctsim.dbc.codec",
        "dctsim.dbc.layout",
        "dctsim.plant.dynamics",
        "dctsim.plant.gearbox.model",
        "dctsim.ecu.single.tcu",
        "dctsim.ecu.gearbox.preselect",
        "dctsim.scenarios.run.runner",
        "dctsim.scenarios.rig.rig",
        "dctsim.scenarios.cli",
    } <= NAMES
    loose = [m for m in NAMES if _room(m) == "dctsim.scenarios" and m != "dctsim.scenarios"]
    assert not loose, f"modules of scenarios/ outside its rooms: {loose}"


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_imports_follow_the_layering(path, module):
    problems = layering_problems(module, TREES[module])
    assert not problems, problems


def test_there_is_no_import_cycle_anywhere():
    found = cycles(import_graph(TREES, NAMES))
    assert not found, found


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_no_private_name_is_used_across_modules(path, module):
    problems = private_problems(TREES[module], NAMES)
    assert not problems, problems


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_every_exception_raised_is_a_dctsim_error(path, module):
    problems = raise_problems(TREES[module], _resolver(module))
    assert not problems, problems


@pytest.mark.parametrize("path, module", MODULES, ids=[m for _, m in MODULES])
def test_modules_are_of_a_readable_size(path, module):
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{module}: {lines} lines (split it by concern)"


def test_folders_are_of_a_readable_size():
    folders: dict[Path, int] = {}
    for path, _ in MODULES:
        if path.name != "__init__.py":
            folders[path.parent] = folders.get(path.parent, 0) + 1
    big = {str(f.relative_to(ROOT)): n for f, n in folders.items() if n > MAX_MODULES}
    assert not big, f"folders of more than {MAX_MODULES} modules (give them rooms): {big}"


# -- each checker catches what it is for ----------------------------------------------------------------
def test_the_checkers_catch_a_planted_cycle_private_access_and_bare_error():
    planted = {
        "dctsim.scenarios.rig.a": ast.parse("import dctsim.scenarios.rig.b\n"),
        "dctsim.scenarios.rig.b": ast.parse("def f():\n    from dctsim.scenarios.rig import a\n"),
    }
    assert cycles(import_graph(planted, set(planted) | {"dctsim.scenarios.rig"})) == [sorted(planted)]
    lazy_cycle = {**TREES, "dctsim.dbc.codec": ast.parse("def f():\n    import dctsim.api\n")}
    assert cycles(import_graph(lazy_cycle, NAMES))  # dbc.codec ← … ← dctsim.api, closed by a lazy import
    private = ast.parse("class A:\n    def f(self, other):\n        return other.master._ack_ids\n")
    assert private_problems(private, NAMES) == ["other.master._ack_ids (line 3): another object's private"]
    own = ast.parse(
        "class A:\n    def __init__(self):\n        self._x = 1\n    def f(self, o):\n        return o._x\n"
    )
    assert private_problems(own, NAMES) == []  # another instance of this module's own class
    bare = ast.parse("def run(x):\n    if x < 0:\n        raise ValueError(x)\n")
    assert raise_problems(bare, lambda name: getattr(builtins, name, None)) == [
        "raise ValueError (line 3): raise a DctsimError"
    ]
    assert layering_problems("dctsim.scenarios.nodes.vehicle", ast.parse("from dctsim.ecu import Tcu\n"))
    assert layering_problems("dctsim.plant.single.node", ast.parse("import dctsim.plant.gearbox.model\n"))


# -- run time ---------------------------------------------------------------------------------------------
def _loaded_after(code: str) -> set[str]:
    script = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_importing_the_ecu_loads_no_plant_module_at_run_time():
    loaded = _loaded_after("import dctsim.ecu, dctsim.ecu.single.node, dctsim.ecu.gearbox.node")
    assert not any(m.startswith("dctsim.plant") for m in loaded)


def test_importing_the_plant_loads_no_ecu_module_at_run_time():
    loaded = _loaded_after("import dctsim.plant, dctsim.plant.single.node, dctsim.plant.gearbox.node")
    assert not any(m.startswith("dctsim.ecu") for m in loaded)


def test_import_dctsim_is_cheap_and_its_api_loads_on_use():
    loaded = _loaded_after("import dctsim")
    assert not any(m.startswith(("dctsim.plant", "dctsim.scenarios", "numba", "matplotlib")) for m in loaded)
    loaded = _loaded_after("import dctsim\ndctsim.Codec")
    assert "dctsim.dbc.codec" in loaded and not any(m.startswith("dctsim.plant") for m in loaded)


def test_the_numba_cache_is_dropped_when_a_plant_source_changes(tmp_path):
    from dctsim.plant.jit import drop_stale_cache

    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "a.f-1.py311.nbi").write_text("old")
    drop_stale_cache(tmp_path)  # no stamp yet: whatever is cached may be stale
    assert not (cache / "a.f-1.py311.nbi").exists() and (cache / "numba-sources.sha256").exists()
    (cache / "a.f-1.py311.nbc").write_text("fresh")
    drop_stale_cache(tmp_path)  # sources unchanged: kept
    assert (cache / "a.f-1.py311.nbc").exists()
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")  # a module of a sub-folder (the physics blocks)
    drop_stale_cache(tmp_path)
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
    found = list(_attributes_set_outside_init(TREES[module]))
    assert not found, [f"{c}.{a} (line {n})" for c, a, n in found]
