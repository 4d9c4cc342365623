"""The package's layers: each module imports only from its own layer or those below it, no two
modules import each other (however indirectly), and no module reaches for another's private names.

core (designs, machines, profiles, spaces, metrics; numpy, and scipy for a Latin hypercube;
no MuJoCo) → model (MJCF ⇄ TwinModel) → sim (runs → trajectories) → evaluation (runs → scored results, anywhere) → measurement (records,
sensors and what is estimated from them) → studies (what users ask of the twin; the spin cycle's
controller reads the drive's estimate) → recording → cli. Every import counts, the ones inside
functions and under TYPE_CHECKING included: a function-local import is still a dependency, only a
later one.

The cycle rule works on modules, not layers: an import of twin.a.b is an edge to the module
twin.a.b (a package's __init__ when twin.a.b is a package). A package's __init__ importing its own
parts (its re-exports) is the package depending on its parts; that alone is no cycle. Importing
twin.a.b runs the __init__ of twin.a first, but that is not counted as an edge (else every part
would depend on its package's re-exports of itself): a part that needs a sibling imports the
sibling's module, never the package.

Private names stay in their module: `from twin.x import _name`, or `mod._name` on an imported twin
module, is refused (dunders excepted). A module whose own name starts with `_` is private to its
package: its siblings may import it, nothing outside.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "twin"
RANK = {"core": 0, "model": 1, "sim": 2, "evaluation": 3, "measurement": 4, "studies": 5,
        "recording": 6, "cli": 7}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(node: ast.ImportFrom, package: str) -> str:
    """The module a `from ... import` reads from, relative imports resolved against the package."""
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) for every twin module the file imports, wherever the import sits."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "twin"]
        elif isinstance(node, ast.ImportFrom):
            mod = _absolute(node, package)
            if mod.split(".")[0] != "twin":
                continue
            # `from twin.sim import engine` imports the submodule twin.sim.engine
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.append((node.lineno, sub if (SRC.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                              or (SRC.parent / Path(*sub.split(".")) / "__init__.py").exists() else mod))
    return found


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in RANK else None


MODULES = sorted(p for p in SRC.rglob("*.py") if "models" not in p.relative_to(SRC).parts)


def test_every_module_is_in_a_layer():
    loose = [str(p.relative_to(SRC)) for p in MODULES
             if _layer(_module_name(p)) is None and p.name not in ("__init__.py", "__main__.py")]
    assert not loose, f"modules outside the layer packages: {loose}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path):
    here = _module_name(path)
    mine = _layer(here)
    if mine is None:  # twin/__init__ (the API map) and __main__ sit above every layer
        return
    bad = []
    for line, mod in _imports(path):
        theirs = _layer(mod)
        if mod == "twin" and not here.startswith("twin.cli"):
            bad.append(f"line {line}: imports the top-level twin API map (import the module itself)")
        elif theirs is not None and theirs != mine and RANK[theirs] >= RANK[mine]:
            bad.append(f"line {line}: {mine} imports {mod} ({theirs} is not below {mine})")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_function_local_and_upward_imports(tmp_path, monkeypatch):
    """The rule can fail: a function-local import of a higher layer is caught."""
    fake = SRC / "core" / "_layer_probe_tmp.py"
    assert not fake.exists()
    fake.write_text("def f():\n    from twin.studies import sweep\n")
    try:
        with pytest.raises(AssertionError, match="core imports twin.studies.sweep"):
            test_imports_point_down(fake)
    finally:
        fake.unlink()


# -- cycles and private names --------------------------------------------------------------------------------
NAMES = {_module_name(p): p for p in MODULES}


def _is_module(name: str) -> bool:
    return name in NAMES


def _graph() -> dict[str, set[str]]:
    return {name: {mod for _, mod in _imports(path) if _is_module(mod) and mod != name}
            for name, path in NAMES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan), each as a sorted list."""
    index, low, on, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _path_within(graph, comp: list[str]) -> str:
    """One cycle through the component, for the message: a -> b -> ... -> a."""
    start, members = comp[0], set(comp)
    seen, path = {start}, [start]
    node = start
    while True:
        nxt = sorted(w for w in graph[node] if w in members)
        back = [w for w in nxt if w == start]
        if back and len(path) > 1:
            return " -> ".join(path + [start])
        fresh = [w for w in nxt if w not in seen]
        if not fresh:
            return " <-> ".join(comp)
        node = fresh[0]
        seen.add(node)
        path.append(node)


def test_no_import_cycle():
    graph = _graph()
    found = [_path_within(graph, comp) for comp in _cycles(graph)]
    assert not found, "import cycles between twin modules:\n" + "\n".join(found)


def test_the_cycle_check_can_fail():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"pkg": {"pkg.part"}, "pkg.part": {"other"}, "other": set()}) == []


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_uses(path: Path) -> list[str]:
    """Private names this module takes from other twin modules (imports, or attributes of an imported module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    aliases: dict[str, str] = {}  # local name -> twin module it is bound to
    bad = []

    def private_module(mod: str) -> bool:
        parts = mod.split(".")
        return any(_private(p) for p in parts) and mod.rpartition(".")[0] != package

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] != "twin":
                    continue
                if private_module(a.name):
                    bad.append(f"line {node.lineno}: imports the private module {a.name}")
                if a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            mod = _absolute(node, package)
            if mod.split(".")[0] != "twin":
                continue
            if private_module(mod):
                bad.append(f"line {node.lineno}: imports from the private module {mod}")
            for a in node.names:
                sub = f"{mod}.{a.name}"
                if _is_module(sub):
                    if private_module(sub):
                        bad.append(f"line {node.lineno}: imports the private module {sub}")
                    aliases[a.asname or a.name] = sub
                elif _private(a.name) and mod != here:
                    bad.append(f"line {node.lineno}: imports the private {a.name} from {mod}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and _private(node.attr) and aliases[node.value.id] != here):
            bad.append(f"line {node.lineno}: uses the private {aliases[node.value.id]}.{node.attr}")
    return bad


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_no_private_name_crosses_modules(path):
    bad = _private_uses(path)
    assert not bad, "\n".join(bad)


def test_the_private_check_sees_imports_and_attributes():
    fake = SRC / "core" / "_private_probe_tmp.py"
    assert not fake.exists()
    fake.write_text("from twin.core.metrics import _peak\nfrom twin.core import metrics\n"
                    "def f():\n    return metrics._peak\n")
    try:
        found = _private_uses(fake)
    finally:
        fake.unlink()
    assert found == ["line 1: imports the private _peak from twin.core.metrics",
                     "line 4: uses the private twin.core.metrics._peak"]


def test_the_cycle_check_sees_function_local_imports_in_files():
    a, b = SRC / "core" / "cycle_probe_a_tmp.py", SRC / "core" / "cycle_probe_b_tmp.py"
    assert not a.exists() and not b.exists()
    a.write_text("from twin.core import cycle_probe_b_tmp\n")
    b.write_text("def f():\n    from twin.core.cycle_probe_a_tmp import f\n")
    try:
        NAMES.update({_module_name(p): p for p in (a, b)})
        found = _cycles(_graph())
    finally:
        for p in (a, b):
            NAMES.pop(_module_name(p), None)
            p.unlink()
    assert ["twin.core.cycle_probe_a_tmp", "twin.core.cycle_probe_b_tmp"] in found
