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


@pytest.mark.parametrize("path", _modules("centroid", "validation", "report", "scenes",
                                          "sunstrip"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_only_render_talks_to_mitsuba(path):
    assert not _imports(path) & MITSUBA


@pytest.mark.parametrize("path", _modules("centroid", "validation", "scenes"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_core_layers_do_not_reach_up(path):
    assert not _imports(path) & {"render", "sunstrip", "typer", "rich"}


@pytest.mark.parametrize("path", _modules("report"), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_report_sits_on_the_science_below_the_jobs(path):
    """report/ presents validation/'s results (and centroid/, detector/, scenes/ names):
    never the renderer, the jobs or the CLI."""
    assert not _imports(path) & (MITSUBA | {"render", "sunstrip", "typer", "rich"})


@pytest.mark.parametrize("path", _modules("validation"), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_science_does_not_know_its_report(path):
    assert "report" not in _imports(path)


def test_the_reports_are_written_by_the_libraries():
    """Markdown and HTML go through markdown-it-py and Jinja2: no module escapes HTML by
    hand (``html``) and the writer imports both."""
    assert {"markdown_it", "jinja2"} <= _imports(ROOT / "report" / "document.py")
    hand = [p.relative_to(ROOT).as_posix() for p in _modules(
        "scenes", "render", "detector", "centroid", "validation", "report", "sunstrip")
        if "html" in _imports(p)]
    assert not hand, hand


def test_one_module_sets_the_variant():
    setters = [p.relative_to(ROOT).as_posix() for p in _modules("render", "sunstrip", "scenes")
               if "set_variant(" in p.read_text()]
    assert setters == ["render/variant.py"]


@pytest.mark.parametrize("path", _modules("centroid"), ids=lambda p: str(p.relative_to(ROOT)))
def test_centroid_does_no_file_io(path):
    assert not _imports(path) & {"os", "io", "pathlib", "OpenEXR", "json", "shutil"}


@pytest.mark.parametrize("path", _modules("detector"), ids=lambda p: str(p.relative_to(ROOT)))
def test_detector_sits_on_scenes_alone(path):
    assert not _imports(path) & {"render", "centroid", "validation", "sunstrip", "mitsuba",
                                 "drjit", "typer", "rich"}


@pytest.mark.parametrize("path", _modules("centroid"), ids=lambda p: str(p.relative_to(ROOT)))
def test_centroid_knows_no_detector_or_validation(path):
    assert not _imports(path) & {"detector", "validation", "render", "sunstrip"}


ONE_DEFINITION = ("ARCSEC", "ARCMIN", "DEG", "DEFAULT_THRESHOLD_FRACTION",
                  "QUANTISATION_VAR_DN2")


def test_units_and_defaults_have_one_definition():
    """A module-level assignment to a shared constant exists once in the packages."""
    where: dict[str, list[str]] = {name: [] for name in ONE_DEFINITION}
    for path in _modules("scenes", "render", "detector", "centroid", "validation", "report",
                         "sunstrip"):
        for node in ast.parse(path.read_text()).body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            for t in targets:
                names = [e.id for e in (t.elts if isinstance(t, ast.Tuple) else [t])
                         if isinstance(e, ast.Name)]
                for n in set(names) & set(ONE_DEFINITION):
                    where[n].append(str(path.relative_to(ROOT)))
    assert {n: len(w) for n, w in where.items()} == dict.fromkeys(ONE_DEFINITION, 1), where


def test_no_threshold_default_is_typed_as_a_number():
    """Every ``threshold_fraction=`` default is the one constant, never a literal 0.1."""
    for path in _modules("centroid", "validation", "report", "sunstrip"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                args = node.args.args + node.args.kwonlyargs
                defaults = [None] * (len(node.args.args) - len(node.args.defaults)) \
                    + node.args.defaults + node.args.kw_defaults
                for arg, default in zip(args, defaults, strict=True):
                    if arg.arg == "threshold_fraction" and isinstance(default, ast.Constant):
                        assert default.value is None, f"{path}:{node.lineno} {node.name}"


JOBS = sorted(p for p in (ROOT / "sunstrip").glob("*.py"))
STORAGE = {"OpenEXR", "zarr", "numcodecs"}


@pytest.mark.parametrize("path", _modules("detector", "render"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_the_physics_layers_do_not_reach_up(path):
    assert not _imports(path) & {"sunstrip", "validation", "centroid", "typer", "rich"}


@pytest.mark.parametrize("path", _modules("sunstrip/datasets"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_the_datasets_package_sits_below_the_jobs(path):
    tree = ast.parse(path.read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    upper = {m for m in modules if m.startswith("sunstrip.") and not m.startswith(
        "sunstrip.datasets")}
    assert not upper, f"imports jobs or the CLI: {upper}"
    assert not _imports(path) & (MITSUBA | {"render", "typer", "rich"})


@pytest.mark.parametrize("path", JOBS, ids=lambda p: str(p.relative_to(ROOT)))
def test_jobs_reach_files_only_through_the_datasets_package(path):
    assert not _imports(path) & STORAGE
    # no job reads another job's files with its own parser
    assert "json.loads(" not in path.read_text() or path.name == "trade_job.py"


def test_only_the_datasets_package_stores_run_directories():
    users = {p.relative_to(ROOT).as_posix() for p in _modules(
        "sunstrip", "scenes", "render", "detector", "centroid", "validation", "report")
        if _imports(p) & STORAGE}
    assert users and all(u.startswith("sunstrip/datasets/") for u in users), users


def _modules_imported(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    return names | {a.name for n in ast.walk(tree) if isinstance(n, ast.Import)
                    for a in n.names}


@pytest.mark.parametrize("path", _modules("sunstrip/gnc"), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_gnc_package_sits_below_the_jobs(path):
    upper = {m for m in _modules_imported(path) if m.startswith("sunstrip.")
             and not m.startswith(("sunstrip.gnc", "sunstrip.datasets"))}
    assert not upper, f"imports jobs or the CLI: {upper}"
    assert not _imports(path) & (MITSUBA | {"render", "typer", "rich"} | STORAGE)


def test_only_the_basilisk_module_imports_basilisk():
    users = {p.relative_to(ROOT).as_posix() for p in _modules(
        "sunstrip", "scenes", "render", "detector", "centroid", "validation", "report")
        if "Basilisk" in _imports(p)}
    assert users == {"sunstrip/gnc/basilisk.py"}
    # and nothing loads it at import time: only a caller that flies Basilisk does
    loaders = {p.relative_to(ROOT).as_posix() for p in _modules("sunstrip")
               if "sunstrip.gnc.basilisk" in _modules_imported(p)}
    assert not loaders, loaders
