"""The package's layers, each importing only the layers below it (`ALLOWED`), and the
import graph without a cycle:

    errors, cli                    the bad-input convention and the entry points' runner
    records                        a run's published records and the measures on them
    robot                          the arm's model, tools and scenes; rotations
    envs                           the batched MuJoCo tasks, their perturbations, rendering
    transforms, algorithms         the controllers (on envs); the losses and stacked agents
    registry                       tasks, controllers and algorithms by name
    training                       the runtime the recipes share (settings, env, runs,
                                   policies, rollouts, videos, actors)
    the package root, recipes      make_env and the gymnasium ids; the recipes
    study                          the studies' definitions, sweep and experiments
    analysis                       tables and figures from records
    tools                          command-line programs on runs (evaluate, export, ...)

The analysis reads records, the registry, a run's settings (`training.config`, the
profiles' rows) and the studies' definitions (the package `study` alone); it runs
nothing. The installed package plans a sweep without the source tree's recipes/ folder.
"""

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
def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py")}


PACKAGES = ("records", "robot", "envs", "transforms", "algorithms", "training", "tools", "study")
ALLOWED = {
    "base": {"base"},
    "records": {"base", "records"},
    "robot": {"base", "robot"},
    "envs": {"base", "robot", "envs"},
    "transforms": {"base", "robot", "envs", "transforms"},
    "algorithms": {"base", "algorithms"},
}
ALLOWED["registry"] = ALLOWED["transforms"] | ALLOWED["algorithms"] | {"registry"}
ALLOWED["training"] = ALLOWED["registry"] | ALLOWED["records"] | {"training"}
ALLOWED["root"] = ALLOWED["training"] | {"root"}
ALLOWED["recipes"] = ALLOWED["training"] | {"recipes"}
ALLOWED["tools"] = ALLOWED["training"] | {"analysis", "study definition", "tools"}
ALLOWED["study"] = ALLOWED["training"] | {"study", "study definition"}
ALLOWED["study definition"] = {"base", "registry"}
ALLOWED["analysis"] = {"base", "records", "registry", "study definition", "analysis"}
SETTINGS = {"torchrl_actionspaces.training.config", "torchrl_actionspaces.training.profiles"}


def layer(module: str) -> str:
    """The layer of a module of the package (see the module's docstring)."""
    name = module.removeprefix("torchrl_actionspaces").removeprefix(".")
    top = name.split(".")[0]
    if name in ("errors", "cli"):
        return "base"
    if name in ("registry", "recipes"):  # recipes/__init__: where the recipe files are
        return "registry"
    if name in ("", "gymnasium_envs"):
        return "root"
    if name == "study":
        return "study definition"
    if top in PACKAGES or top in ("recipes", "analysis"):
        return top
    raise AssertionError(f"{module}: no layer")


def allowed(importer: str, target: str) -> bool:
    """Whether module `importer` may import module `target` of the package."""
    if layer(importer) == "analysis" and target in SETTINGS:
        return True
    return layer(target) in ALLOWED[layer(importer)]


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


def test_each_layer_imports_only_the_layers_below_it():
    crossing = sorted(
        f"{module} ({layer(module)}) -> {target} ({layer(target)})"
        for module, targets in GRAPH.items()
        for target in targets
        if not allowed(module, target)
    )
    assert not crossing


def module_level_imports(module: str) -> set[str]:
    """The package's modules `module` imports when it is imported: its top-level
    imports, those in top-level `if`/`try` blocks but `if TYPE_CHECKING:` (imports in
    functions run later, if at all)."""
    found: set[str] = set()

    def visit(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                for alias in node.names:
                    name = f"{node.module}.{alias.name}"
                    found.add(name if name in MODULES else node.module)
            elif isinstance(node, ast.If) and "TYPE_CHECKING" not in ast.unparse(node.test):
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)

    visit(ast.parse(MODULES[module].read_text()).body)
    return (found & MODULES.keys()) - {module}


def longest_chain_to_the_envs() -> list[str]:
    """The longest simple path of module-level imports from a recipe module to the first
    module of `envs` it reaches, both counted."""
    graph = {module: module_level_imports(module) for module in MODULES}
    best: list[str] = []

    def walk(path: list[str]) -> None:
        nonlocal best
        if path[-1].startswith("torchrl_actionspaces.envs"):
            best = max(best, path, key=len)
            return
        for target in sorted(graph[path[-1]] - set(path)):
            walk([*path, target])

    for recipe in sorted(m for m in MODULES if m.startswith("torchrl_actionspaces.recipes.")):
        walk([recipe])
    return best


def test_a_recipe_reaches_the_envs_through_at_most_eight_modules():
    """recipe -> training -> registry -> controller -> controller base -> env: a
    training module importing another on the way to the registry, or a controller
    another controller, shows here."""
    chain = longest_chain_to_the_envs()
    assert 0 < len(chain) <= 8, " -> ".join(chain)


def test_the_package_root_holds_only_its_entry_points():
    """make_env and the registry's views (`__init__`), the registry, the bad-input
    errors, the command lines' runner and the gymnasium ids."""
    root = {path.name for path in PACKAGE.glob("*.py")}
    assert root == {"__init__.py", "registry.py", "errors.py", "cli.py", "gymnasium_envs.py"}


CHECK_IMPORTS = """
import importlib, sys
for name in sys.argv[2:]:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] == "torchrl_actionspaces")
bad = [m for m in loaded if m.startswith(tuple(sys.argv[1].split(",")))]
print("\\n".join(bad))
print("submitit" if "submitit" in sys.modules else "")
"""


LIBRARY = ("base", "records", "robot", "envs", "transforms", "algorithms", "registry", "training")


@pytest.mark.parametrize(
    ("name", "forbidden"),
    [
        (
            "library",
            "torchrl_actionspaces.tools,torchrl_actionspaces.study,torchrl_actionspaces.analysis",
        ),
        ("analysis", "torchrl_actionspaces.tools,torchrl_actionspaces.study."),
    ],
)
def test_a_fresh_interpreter_importing_a_layer_loads_nothing_above_it(name, forbidden):
    """Every module of the layer imported in one fresh interpreter: none of the layers
    above it is loaded, nor (for the library and the analysis) submitit."""
    layers = LIBRARY if name == "library" else ("analysis",)
    modules = sorted(
        m for m in MODULES if layer(m) in layers and not m.endswith("__main__")
    )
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
        [sys.executable, "-m", "torchrl_actionspaces.study.sweep", "--root", str(root),
         "--tasks", "hammer", "--controllers", "torque", "--algorithms", "ppo,sac",
         "--seeds", "0", "--study", "--dry-run"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    recipe = site / "torchrl_actionspaces" / "recipes" / "ppo.py"
    assert f"{recipe} task=hammer controller=torque seeds=0 total_frames=1000000" in done.stdout
    assert "# sac/hammer/torque/seeds 0: profile=released" in done.stdout
