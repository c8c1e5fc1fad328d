"""The package's layers: the library (envs, controllers, algorithms, recipes, training
runtime), the study (`torchrl_actionspaces.study`: plan, launchers, publishing) and the
analysis (`torchrl_actionspaces.analysis`). The library imports neither of the others,
the two import not each other, and no module imports itself through others (the
import graph has no cycle). The installed package plans a sweep without the source
tree's recipes/ folder."""

import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torchrl_actionspaces"
# `python -m torchrl_actionspaces.<name>` entry points kept where the documented
# commands have them, each forwarding to its layer's module
ENTRY_POINTS = {
    "torchrl_actionspaces.sweep": "study",
    "torchrl_actionspaces.ablation": "analysis",
    "torchrl_actionspaces.beside": "analysis",
    "torchrl_actionspaces.exploration": "analysis",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py")}


def layer(module: str) -> str:
    if module in ENTRY_POINTS:
        return ENTRY_POINTS[module]
    for name in ("study", "analysis"):
        if module == f"torchrl_actionspaces.{name}" or module.startswith(
            f"torchrl_actionspaces.{name}."
        ):
            return name
    return "library"


def imports(module: str) -> set[str]:
    """The package's modules `module` imports anywhere in its code (functions included):
    `from a.b import c` imports a.b.c where that is a module, else a.b (whose name it
    takes; a package's `__init__` that the import runs first is not counted)."""
    found = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert not node.level, f"{module}: a relative import"
            names = [
                f"{node.module}.{alias.name}"
                if f"{node.module}.{alias.name}" in MODULES
                else node.module
                for alias in node.names
            ]
        else:
            continue
        found |= {name for name in names if name in MODULES}
    return found - {module}


GRAPH = {module: imports(module) for module in MODULES}


def test_the_import_graph_has_no_cycle():
    done, active, cycles = set(), [], []

    def visit(module: str) -> None:
        if module in active:
            cycles.append(active[active.index(module) :] + [module])
            return
        if module in done:
            return
        active.append(module)
        for target in sorted(GRAPH[module]):
            visit(target)
        active.pop()
        done.add(module)

    for module in sorted(GRAPH):
        visit(module)
    assert not cycles, [" -> ".join(cycle) for cycle in cycles]


def test_no_module_imports_names_from_the_package_root():
    """The root's `make_env`, `TASKS` and `CONTROLLERS` are for users: a module taking
    them from the root would import the whole package before itself."""
    offenders = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "torchrl_actionspaces":
                names = [a.name for a in node.names]
                if any(f"torchrl_actionspaces.{name}" not in MODULES for name in names):
                    offenders.append((module, names))
    assert not offenders


@pytest.mark.parametrize(
    ("importer", "forbidden"),
    [("library", {"study", "analysis"}), ("analysis", {"study"}), ("study", {"analysis"})],
)
def test_each_layer_imports_only_what_is_below_it(importer, forbidden):
    crossing = sorted(
        f"{module} -> {target}"
        for module, targets in GRAPH.items()
        if layer(module) == importer
        for target in targets
        if layer(target) in forbidden
    )
    assert not crossing
    assert {layer(m) for m in MODULES} == {"library", "study", "analysis"}


CHECK_IMPORTS = """
import importlib, sys
for name in sys.argv[2:]:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] == "torchrl_actionspaces")
bad = [m for m in loaded if m.startswith(tuple(sys.argv[1].split(",")))]
print("\\n".join(bad))
print("submitit" if "submitit" in sys.modules else "")
"""


@pytest.mark.parametrize(
    ("name", "forbidden"),
    [
        ("library", "torchrl_actionspaces.study,torchrl_actionspaces.analysis"),
        ("analysis", "torchrl_actionspaces.study"),
    ],
)
def test_a_fresh_interpreter_importing_a_layer_loads_nothing_above_it(name, forbidden):
    """Every module of the layer imported in one fresh interpreter: none of the layers
    above it is loaded, nor (for the library and the analysis) submitit."""
    modules = sorted(m for m in MODULES if layer(m) == name and not m.endswith("__main__"))
    done = subprocess.run(
        [sys.executable, "-c", CHECK_IMPORTS, forbidden, *modules],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [], done.stdout


def test_the_installed_package_plans_a_sweep_without_the_source_tree(tmp_path):
    """A wheel of the package holds the recipes and their settings; installed on its own
    (no source tree on the path, another working directory), its sweep plans and
    dry-runs a cell, the recipe under the installed package."""
    source = tmp_path / "source"  # a copy: the build writes build/ and *.egg-info into it
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    shutil.copytree(PACKAGE, source / PACKAGE.name, ignore=shutil.ignore_patterns("__pycache__"))
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--wheel-dir", str(tmp_path / "wheel"), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "wheel").glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for name in ("ppo.py", "ppo.yaml", "sac.py", "sac.yaml"):
        assert f"torchrl_actionspaces/recipes/{name}" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    root = tmp_path / "runs"
    done = subprocess.run(
        [sys.executable, "-m", "torchrl_actionspaces.sweep", "--root", str(root),
         "--tasks", "hammer", "--controllers", "torque", "--algorithms", "ppo,sac",
         "--seeds", "0", "--study", "--dry-run"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    recipe = site / "torchrl_actionspaces" / "recipes" / "ppo.py"
    assert f"{recipe} task=hammer controller=torque seeds=0 total_frames=1000000" in done.stdout
    assert "# sac/hammer/torque/seeds 0: profile=released" in done.stdout
