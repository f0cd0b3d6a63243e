"""The package's layers point one way (DESIGN.md §3): nothing outside `cli/`
imports the command line, plain data (`model/`) knows no MuJoCo, the GA
(`search/`) knows no physics, and each layer imports only those below it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).parent.parent / "src" / "patagia"

# each part of the package, and the parts it may import (besides itself)
ALLOWED = {
    "errors": set(),
    "files": set(),
    "model": {"errors", "files"},
    "runs": {"errors", "files", "model"},
    "search": {"errors", "model"},
    "sim": {"errors", "files", "model", "_core"},
    "stages": {"errors", "files", "model", "runs", "search", "sim"},
    "viz": {"errors", "files", "model", "runs", "sim", "_core"},
    "bench": {"errors", "model", "sim", "_core"},
    "cli": {"errors", "files", "model", "runs", "search", "sim", "stages", "viz", "bench"},
}
# third-party modules that are physics: a layer without "sim" may not import them
PHYSICS = {"mujoco"}


def _part(module: str) -> str:
    """'patagia.sim.episode' -> 'sim'."""
    return module.split(".")[1] if module.count(".") else ""


def _imports(file: Path) -> list[str]:
    """Every module `file` imports, absolute (patagia.x.y or a third-party name)."""
    rel = file.relative_to(PKG.parent).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    out = []
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                if node.module is None:  # from . import x, y: each is a module
                    out += [f"{mod}.{a.name}" for a in node.names]
                    continue
            else:
                mod = node.module or ""
            out.append(mod)
    return out


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if p.name != "__init__.py" or p.parent != PKG)


def test_every_module_belongs_to_a_known_layer():
    for f in _modules():
        part = f.relative_to(PKG).parts[0].removesuffix(".py")
        assert part in ALLOWED, f"{f}: a part of the package that test_layers.py does not know"


@pytest.mark.parametrize("file", _modules(), ids=lambda f: str(f.relative_to(PKG)))
def test_module_imports_only_the_layers_below_it(file):
    part = file.relative_to(PKG).parts[0].removesuffix(".py")
    allowed = ALLOWED[part] | {part}
    for mod in _imports(file):
        top = mod.split(".")[0]
        if top == "patagia":
            used = _part(mod) or mod
            assert used in allowed, f"{file.relative_to(PKG)} imports {mod} ({part} may use " \
                                    f"{', '.join(sorted(allowed))})"
        elif top in PHYSICS:
            assert "sim" in allowed, f"{file.relative_to(PKG)} imports {mod}: {part} knows " \
                                     "no physics"


def test_nothing_outside_cli_imports_the_command_line():
    for f in _modules():
        if f.relative_to(PKG).parts[0] == "cli":
            continue
        bad = [m for m in _imports(f) if m == "patagia.cli" or m.startswith("patagia.cli.")]
        assert not bad, f"{f.relative_to(PKG)} imports the command line: {bad}"


def test_plain_data_and_the_ga_load_without_mujoco():
    code = ("import sys\n"
            "import patagia, patagia.errors, patagia.files, patagia.runs\n"
            "import patagia.model.config, patagia.model.genome, patagia.model.operators\n"
            "import patagia.model.brain, patagia.model.paths, patagia.search.ga\n"
            "bad = [m for m in ('mujoco', 'patagia._core', 'patagia.sim') if m in sys.modules]\n"
            "assert not bad, bad\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_public_api_is_there():
    import patagia

    for name in patagia.__all__:
        assert getattr(patagia, name) is not None
    with pytest.raises(AttributeError):
        patagia.no_such_name  # noqa: B018
