"""The documents: the README is a guide of at most 300 lines and the results page at
most 250; every file, module and symbol the README (and the docs/ pages that describe
the code) names exists; every link in README.md and under docs/ resolves, anchors
included; the README's test command is the one CI runs; and the README's hand-composed
env runs."""

import builtins
import functools
import importlib
import inspect
import os
import pkgutil
import re
import shlex
from pathlib import Path

import pytest
import yaml

import torchrl_actionspaces

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results" / "README.md"
DOCS = ROOT / "docs"
# pages whose named files and symbols are checked (docs/reproduction.md names the
# released code's files, which are not in this repository)
GUIDES = [
    README,
    DOCS / "design.md",
    DOCS / "performance.md",
    DOCS / "profiles.md",
    RESULTS,
    DOCS / "results" / "appendix.md",
]
# names a run, an evaluation or the analysis writes (not files of the repository)
RUN_OUTPUTS = {
    "aggregate.md", "checkpoints/", "config.yaml", "curves.pdf", "curves.png", "episodes.csv",
    "episodes.csv.gz", "episodes.npz", "eval.json", "run.lock", "summary.json", "table.md",
    "table.tex",
}  # fmt: skip
OUTPUT_PREFIXES = ("runs/", "output_dir", "seed<k>", "/tmp/", "ROOT/", "DIR")
EXTENSIONS = {
    "py", "yaml", "md", "xml", "toml", "sbatch", "lock", "json", "npz", "png", "pdf", "gif",
    "mp4", "tex", "csv", "gz", "txt",
}  # fmt: skip
# generated fragments pasted into the results page, their links relative to it
FRAGMENTS = {DOCS / "results" / "study" / "videos" / "policies.md"}
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".ruff_cache"}
TOP_SKIP = {".venv", "runs", "wandb", "build"}  # only at the top of the work tree


def code_spans(text: str) -> list[str]:
    """The inline code spans of a markdown text (fenced blocks left out)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.findall(r"`([^`\n]+)`", text)


def fenced_blocks(text: str) -> list[str]:
    return re.findall(r"```\w*\n(.*?)```", text, flags=re.S)


def repository_paths() -> set[str]:
    """Every file and directory of the work tree, relative to it (directories also with
    a trailing slash), outside what is not committed (the venv, run outputs, caches)."""
    paths = set()
    for folder, dirs, files in os.walk(ROOT):
        rel = Path(folder).relative_to(ROOT)
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS and (rel.parts or d not in TOP_SKIP)]
        for name in dirs + files:
            paths.add((rel / name).as_posix())
        paths |= {(rel / name).as_posix() + "/" for name in dirs}
    return paths


PATHS = repository_paths()


def exists(token: str) -> bool:
    """A repository path, or the end of one after a '/' (`envs/__init__.py`,
    `study/settings.md`, a bare `hammer.py`); a template (`transforms/<name>.py`,
    `working*/`) needs the directory before its first placeholder."""
    cut = min((token.index(c) for c in "<*" if c in token), default=None)
    if cut is not None:
        token = token[:cut].rsplit("/", 1)[0] + "/" if "/" in token[:cut] else ""
        if not token:
            return True
    token = token.removeprefix("./")
    return any(p == token or p.endswith("/" + token) for p in PATHS)


TOPS = ("recipes/", "docs/", "benchmarks/", "tests/", "slurm/", "torchrl_actionspaces/")


def path_tokens(text: str) -> list[str]:
    """What reads as a path of this repository: inline code without spaces, `=`, `(`
    or `:` that has a '/' or a file extension, and the words of code blocks and of
    longer inline code that start with a top-level folder."""
    tokens = []
    for span in code_spans(text):
        span = span.rstrip(".,;")
        if re.search(r"[\s=(:\"'\[]", span) or span.startswith("-") or "-v0" in span:
            continue
        has_ext = "." in span and span.rsplit(".", 1)[1] in EXTENSIONS
        if "/" in span or has_ext:
            tokens.append(span)
    for block in [*fenced_blocks(text), *(s for s in code_spans(text) if " " in s)]:
        for word in block.split():
            if word.startswith(TOPS) and "-v0" not in word:
                tokens.append(word.rstrip("\\,;"))
    return [
        t
        for t in tokens
        if t not in RUN_OUTPUTS and not t.startswith(OUTPUT_PREFIXES) and not t.startswith("http")
    ]


def resolve(dotted: str):
    """The object `torchrl_actionspaces.a.b.c` names: the longest importable module
    prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(dotted)


MODULES = [
    info.name
    for info in pkgutil.walk_packages(torchrl_actionspaces.__path__, "torchrl_actionspaces.")
]
SHORT_MODULES = {name.rsplit(".", 1)[1]: name for name in MODULES}


@functools.cache
def known_names() -> set[str]:
    """Names defined by the package (module globals, attributes and parameters of its
    classes and functions, the registered tasks and controllers, the recipes' config
    keys), builtins, and the words of the code."""
    names = (
        set(dir(builtins)) | set(torchrl_actionspaces.TASKS) | set(torchrl_actionspaces.CONTROLLERS)
    )
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        names |= set(vars(module))
        for obj in vars(module).values():
            if getattr(obj, "__module__", "").startswith("torchrl_actionspaces"):
                if inspect.isclass(obj):
                    names |= set(dir(obj))
                    functions = [obj.__init__]
                else:
                    functions = [obj] if callable(obj) else []
                for function in functions:
                    try:
                        names |= set(inspect.signature(function).parameters)
                    except (TypeError, ValueError):
                        pass

    def keys(node) -> set[str]:
        if not isinstance(node, dict):
            return set()
        return set(node) | {k for value in node.values() for k in keys(value)}

    for config in (ROOT / "torchrl_actionspaces" / "recipes").glob("*.yaml"):
        names |= keys(yaml.safe_load(config.read_text()))
    # and the words of the code (the tests' names, the TorchRL and MuJoCo names the
    # benchmarks use, environment variables, the ablation's commands)
    code = [*(ROOT / "torchrl_actionspaces").rglob("*.py"), *(ROOT / "tests").glob("*.py")]
    code += [*(ROOT / "benchmarks").glob("*.py"), *(ROOT / "recipes").glob("*.py")]
    code += [*DOCS.glob("*.py"), *DOCS.rglob("commands.sh")]
    for path in code:
        names |= set(re.findall(r"\b[A-Za-z_]\w*\b", path.read_text()))
    return names


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    heading = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", heading).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(m) for m in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}


def links(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return re.findall(r"\]\(([^)\s]+)\)", text) + re.findall(r'src="([^"]+)"', text)


def test_the_readme_and_the_results_page_keep_their_lengths():
    assert len(README.read_text().splitlines()) <= 300
    assert len(RESULTS.read_text().splitlines()) <= 250


def test_the_readme_starts_with_a_table_of_contents_whose_links_work():
    text = README.read_text()
    head = text[: text.index("\n## ")]
    targets = re.findall(r"\]\(#([\w-]+)\)", head)
    assert len(targets) >= 10, targets
    assert set(targets) <= anchors(README), set(targets) - anchors(README)
    headings = [slug(h) for h in re.findall(r"^## (.+)$", text, flags=re.M)]
    assert set(headings) <= set(targets), set(headings) - set(targets)


@pytest.mark.parametrize(
    "page",
    [*sorted(set(DOCS.rglob("*.md")) - FRAGMENTS), README],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_every_link_resolves(page):
    """Every relative link (and <img src>) of README.md and of each page under docs/
    points at a file of the repository, and an anchor at a heading of that page."""
    broken = []
    for link in links(page):
        if re.match(r"^[a-z]+:", link):  # http:, https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            broken.append(link)
        elif anchor and path.suffix == ".md" and anchor not in anchors(path):
            broken.append(link)
    assert not broken, broken


@pytest.mark.parametrize("page", GUIDES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_the_page_names_exists(page):
    tokens = path_tokens(page.read_text())
    assert tokens
    missing = sorted({t for t in tokens if not exists(t)})
    assert not missing, missing


@pytest.mark.parametrize("page", GUIDES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_module_and_symbol_the_page_names_exists(page):
    """`torchrl_actionspaces.x.y` anywhere, and `module.name` in inline code for a module
    of the package (`registry.controller_defaults`, `registry.study_controllers`)."""
    text = page.read_text()
    missing = []
    for dotted in set(re.findall(r"\btorchrl_actionspaces(?:\.[A-Za-z_]\w*)+", text)):
        try:
            resolve(dotted.removesuffix(".py"))
        except (ImportError, AttributeError):
            missing.append(dotted)
    for span in code_spans(text):
        for module, name in re.findall(r"(?<![\w.])([a-z_]+)\.([A-Za-z_]\w*)", span):
            if module in SHORT_MODULES and name not in EXTENSIONS:
                try:
                    resolve(f"{SHORT_MODULES[module]}.{name}")
                except (ImportError, AttributeError):
                    missing.append(f"{module}.{name}")
    assert not missing, missing


IDENTIFIER = re.compile(
    r"^([A-Z][a-z0-9]+[A-Za-z0-9]*|[A-Z][A-Z0-9]*_[A-Z0-9_]+|[A-Z]{2,}|[a-z][a-z0-9]*(_[a-z0-9]+)+)$"
)


@pytest.mark.parametrize(
    "page", [*GUIDES, DOCS / "reproduction.md"], ids=lambda p: str(p.relative_to(ROOT))
)
def test_every_name_the_page_gives_in_code_is_defined(page):
    """Inline code that is one identifier in CamelCase, UPPER_CASE or snake_case (a
    class, a constant, a function, a setting, a test) is a name the package defines or
    its code uses."""
    spans = {span for span in code_spans(page.read_text()) if IDENTIFIER.match(span)}
    if page == README:
        assert {"HammerEnv", "ImpedanceController", "CONTROLLERS", "controller_defaults"} <= spans
    missing = sorted(spans - known_names())
    assert not missing, missing


def test_the_readme_test_command_is_the_one_ci_runs():
    assert "make test" in README.read_text()
    assert (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1] == "make test"
    assert re.search(r"^test: ", (ROOT / "Makefile").read_text(), flags=re.M)


def test_the_readmes_hand_composed_env_runs():
    """The README's snippet under "Compose an env by hand", with 2 worlds and 3 steps."""
    text = README.read_text()
    section = text[text.index("## Compose an env by hand") :]
    code = fenced_blocks(section)[0]
    assert "TransformedEnv(HammerEnv(num_envs=16" in code and "rollout(30)" in code
    code = code.replace("num_envs=16", "num_envs=2").replace("rollout(30)", "rollout(3)")
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["rollout"].batch_size == (2, 3)
    assert namespace["score"].shape == (2, 1)


def test_the_readmes_commands_run_in_the_venv_they_set_up():
    """The project is installed in `.venv` (by make, or by hand): the README activates it
    before its first `python` command, so that the commands find the package."""
    text = README.read_text()
    first_python = min(
        text.index(block) + match.start()
        for block in fenced_blocks(text)
        for match in re.finditer(r"^python ", block, flags=re.M)
    )
    activations = [m.start() for m in re.finditer(r"source \.venv/bin/activate", text)]
    assert activations and activations[0] < first_python
    install = text[text.index("## Install") : text.index("## Compose an env by hand")]
    make_block = next(b for b in fenced_blocks(install) if "make demo" in b)
    assert "source .venv/bin/activate" in make_block  # make does not activate the shell


STUDY_COMMAND_PAGES = [
    README,
    ROOT / "slurm" / "README.md",
    ROOT / "slurm" / "sweep.sbatch",
    ROOT / "torchrl_actionspaces" / "study" / "sweep.py",
]
SLURM_OPTIONS = {"--launcher", "--partition", "--time", "--cpus", "--mem", "--slurm-extra"}


def sweep_commands(page: Path) -> list[list[str]]:
    """The sweep commands a page shows (continued lines joined, a script's comment
    marks and a line's trailing comment dropped), as argument lists after the module."""
    lines = [re.sub(r"^#\s*", "", line) for line in page.read_text().splitlines()]
    text = re.sub(r"\\\n\s*", " ", "\n".join(lines))
    found = re.findall(r"^\s*python -m torchrl_actionspaces\.study\.sweep\b([^\n#`]*)", text, re.M)
    return [shlex.split(args) for args in found]


@pytest.mark.parametrize("page", STUDY_COMMAND_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_documented_commands_for_the_study_run_the_study(page, tmp_path, capsys):
    """A sweep command with `--root runs/study` runs the study: `--study`, which plans
    the study's profile and budgets (here checked with --dry-run on one cell)."""
    from torchrl_actionspaces.study import sweep

    commands = [args for args in sweep_commands(page) if "runs/study" in args]
    assert commands, page
    for args in commands:
        assert "--study" in args, args
        kept, skip = [], False
        for arg in args:
            if skip:
                skip = False
            elif arg in SLURM_OPTIONS or arg in ("--write-commands", "--root"):
                skip = True
            else:
                kept.append(arg)
        one_cell = ["--tasks", "hammer", "--controllers", "torque", "--seeds", "0"]
        assert sweep.main([*kept, "--root", str(tmp_path), *one_cell, "--dry-run"]) == 0
        out = capsys.readouterr().out
        assert "fresh   sac/hammer/torque/seeds 0 (500000 steps each)" in out, out
        assert "# sac/hammer/torque/seeds 0: profile=released" in out, out


def test_the_readmes_evaluate_commands_write_nothing_into_committed_folders():
    """`evaluate` writes its report beside what it evaluates unless `--out` says where:
    a README command evaluating a committed actor or run (under docs/) says `--out`,
    outside docs/."""
    text = README.read_text()
    blocks = re.sub(r"\\\n\s*", " ", "\n".join(fenced_blocks(text)))  # one command a line
    prose = re.sub(r"```.*?```", "", text, flags=re.S).replace("\n", " ")  # spans may wrap
    found = re.findall(r"python -m torchrl_actionspaces\.tools\.evaluate\b([^\n#]*)", blocks)
    found += re.findall(r"`python -m torchrl_actionspaces\.tools\.evaluate\b([^`]*)`", prose)
    commands = [shlex.split(args) for args in found]
    assert any(args[0].startswith("docs/") for args in commands)  # a committed actor
    for args in commands:
        if args[0].startswith("docs/"):
            assert "--out" in args, args
            assert not args[args.index("--out") + 1].startswith("docs/"), args
