"""House rules, read from the source with ``ast``: who may import Mitsuba, who sets it up."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MITSUBA = {"mitsuba", "drjit"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _modules(*packages: str) -> list[Path]:
    return [p for pkg in packages for p in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize("path", _modules("centroid", "validation", "scenes", "sunstrip"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_only_render_talks_to_mitsuba(path):
    assert not _imports(path) & MITSUBA


@pytest.mark.parametrize("path", _modules("centroid", "validation", "scenes"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_core_layers_do_not_reach_up(path):
    assert not _imports(path) & {"render", "sunstrip", "typer", "rich"}


def test_one_module_sets_the_variant():
    setters = [p.relative_to(ROOT).as_posix() for p in _modules("render", "sunstrip", "scenes")
               if "set_variant(" in p.read_text()]
    assert setters == ["render/variant.py"]


@pytest.mark.parametrize("path", _modules("centroid"), ids=lambda p: str(p.relative_to(ROOT)))
def test_centroid_does_no_file_io(path):
    assert not _imports(path) & {"os", "io", "pathlib", "OpenEXR", "json", "shutil"}
