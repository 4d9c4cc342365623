"""The package's layers: each module imports only from its own layer or those below it.

core (designs, machines, profiles, spaces, metrics; numpy only) → model (MJCF ⇄ TwinModel) →
sim (runs → trajectories) → evaluation (runs → scored results, anywhere) → studies and
measurement (what users ask of the twin) → recording → cli. Every import counts, the ones inside
functions included: a function-local import is still a dependency, only a later one.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "twin"
RANK = {"core": 0, "model": 1, "sim": 2, "evaluation": 3, "studies": 4, "measurement": 4,
        "recording": 5, "cli": 6}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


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
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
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
