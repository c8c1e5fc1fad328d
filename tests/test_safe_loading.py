"""Loading a checkpoint or a policy runs no code from it: a checkpoint holding
an object that would run code when unpickled is refused by resume, by `load_policies`,
by `evaluate` and by the converter, with an `error:` line, and the code does not run; an
old-format checkpoint is refused until converted; the package has no unrestricted
unpickling; an exported actor acts as its checkpoint's."""

import ast
import gc
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from test_cli import cli_error
from test_recipes import SMALL, recipe, run
from test_resume import assert_identical

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.tools import convert_checkpoints, evaluate
from torchrl_actionspaces.tools.export import export_actors
from torchrl_actionspaces.training.actors import load_actor
from torchrl_actionspaces.training.runs import load_checkpoint
from torchrl_actionspaces.training.trained import load_policies

ROOT = Path(__file__).resolve().parents[1]

FRAMES = 1024  # the trained run's one checkpoint


class RunsCode:
    """Unpickled, it writes `marker`: any code a hostile checkpoint could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').write('ran')",)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A one-seed PPO run of FRAMES steps, to copy from."""
    out = tmp_path_factory.mktemp("trained")
    run("ppo", out, f"total_frames={FRAMES}", "logger.backend=none")
    return out


def checkpoint_of(run_dir: Path) -> Path:
    return run_dir / "seed0" / "checkpoints" / f"ckpt_{FRAMES:012d}.pt"


@pytest.fixture
def hostile(trained, tmp_path) -> tuple[Path, Path]:
    """A copy of the trained run whose checkpoint holds a RunsCode, and its marker."""
    run_dir, marker = tmp_path / "run", tmp_path / "code_ran"
    shutil.copytree(trained, run_dir)
    torch.save({"frames": FRAMES, "agents": {"x": RunsCode(marker)}}, checkpoint_of(run_dir))
    return run_dir, marker


def test_the_hostile_checkpoint_runs_code_when_unpickled_without_restriction(hostile):
    """The control: what the other tests refuse does run code under torch.load's
    weights_only=False, which resume and load_policies used."""
    run_dir, marker = hostile
    torch.load(checkpoint_of(run_dir), weights_only=False)
    assert marker.read_text() == "ran"


def test_resume_refuses_a_checkpoint_that_would_run_code(hostile, capsys):
    run_dir, marker = hostile
    argv = [*SMALL["ppo"], f"output_dir={run_dir}", f"total_frames={2 * FRAMES}", "resume=true"]
    message = cli_error(capsys, recipe("ppo").main, [*argv, "logger.backend=none"])
    assert "not only tensors and plain data" in message and "convert_checkpoints" in message
    assert not marker.exists()


def test_load_policies_and_evaluate_refuse_a_checkpoint_that_would_run_code(hostile, capsys):
    run_dir, marker = hostile
    with pytest.raises(InputError, match="not only tensors and plain data"):
        load_policies(run_dir)
    message = cli_error(capsys, evaluate.main, [str(run_dir), "--episodes", "1"], "evaluate")
    assert str(checkpoint_of(run_dir)) in message
    assert not marker.exists()
    assert not (run_dir / "eval.json").exists()


def test_the_converter_refuses_a_checkpoint_that_would_run_code(hostile, capsys):
    run_dir, marker = hostile
    before = checkpoint_of(run_dir).read_bytes()
    message = cli_error(capsys, convert_checkpoints.main, [str(run_dir)], "convert")
    assert "never held" in message and "GLOBAL exec" in message
    assert not marker.exists()
    assert checkpoint_of(run_dir).read_bytes() == before


def old_format(payload: dict) -> dict:
    """`payload` as checkpoints held it before they became plain data: the worlds'
    arrays and numpy's RNG key as numpy arrays, the collector's carried step as a
    TensorDict."""
    env, (name, key, *rest) = payload["env"], payload["rng"]["numpy"]
    carried = env["carried"]
    return {
        **payload,
        "env": {
            **env,
            "worlds": {k: v.numpy() for k, v in env["worlds"].items()},
            "carried": TensorDict(carried, batch_size=[len(carried["observation"])]),
        },
        "rng": {**payload["rng"], "numpy": (name, key.numpy(), *rest)},
    }


def test_an_old_checkpoint_is_refused_until_converted_and_then_resumes(trained, tmp_path, capsys):
    """A checkpoint of the format before plain data stops resume with the converter's
    command; converted, it is the checkpoint the run wrote, bit for bit (a second
    conversion leaves it alone), and the run resumes from it."""
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    path = checkpoint_of(run_dir)
    written = load_checkpoint(path)
    torch.save(old_format(written), path)
    argv = [*SMALL["ppo"], f"output_dir={run_dir}", f"total_frames={2 * FRAMES}", "resume=true"]
    argv.append("logger.backend=none")
    message = cli_error(capsys, recipe("ppo").main, argv)
    assert "numpy" in message
    command = f"python -m torchrl_actionspaces.tools.convert_checkpoints {run_dir / 'seed0'}"
    assert f"`{command}`" in message
    gc.collect()  # the refused run's lock on the seed lives as long as its objects

    assert convert_checkpoints.main([str(run_dir)]) == 0
    assert "converted 1 checkpoint(s); 0 already plain" in capsys.readouterr().out
    assert_identical(load_checkpoint(path), written)
    assert convert_checkpoints.main([str(path)]) == 0
    assert "converted 0 checkpoint(s); 1 already plain" in capsys.readouterr().out
    (summary,) = recipe("ppo").main(argv)
    assert summary["frames"] == 2 * FRAMES


# --- corrupt files ---------------------------------------------------------------------------
RANDOM_BYTES = np.random.default_rng(0).bytes(5000)  # torch.load: "Unsupported operand 95"


@pytest.fixture
def copied(trained, tmp_path) -> Path:
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    return run_dir


def resume_argv(run_dir: Path) -> list[str]:
    return [*SMALL["ppo"], f"output_dir={run_dir}", f"total_frames={2 * FRAMES}", "resume=true"]


def test_a_checkpoint_of_random_bytes_is_called_corrupt(copied, capsys):
    """Resume, evaluate and the converter each stop with one error line that calls the
    file corrupt, not a checkpoint holding objects to convert."""
    path = checkpoint_of(copied)
    path.write_bytes(RANDOM_BYTES)
    commands = [
        (recipe("ppo").main, [*resume_argv(copied), "logger.backend=none"], "ppo.py"),
        (evaluate.main, [str(copied), "--episodes", "1"], "evaluate"),
        (convert_checkpoints.main, [str(copied)], "convert"),
    ]
    for main, argv, prog in commands:
        message = cli_error(capsys, main, argv, prog)
        assert message.startswith(f"{path} is corrupt"), message
        assert "not only tensors" not in message and "convert_checkpoints" not in message
        gc.collect()  # the refused run's lock on the seed lives as long as its objects
    assert path.read_bytes() == RANDOM_BYTES
    with pytest.raises(InputError, match="is corrupt"):
        load_policies(copied)


@pytest.mark.parametrize("text", ["task: [hammer\nseed: 0\n", "just words\n", "\x00\x01\x02"])
def test_a_malformed_config_is_called_corrupt(copied, capsys, text):
    """A config.yaml that is not YAML, or not a mapping of settings: resume and evaluate
    stop with one error line calling it corrupt."""
    config = copied / "seed0" / "config.yaml"
    config.write_text(text)
    for main, argv, prog in [
        (recipe("ppo").main, [*resume_argv(copied), "logger.backend=none"], "ppo.py"),
        (evaluate.main, [str(copied), "--episodes", "1"], "evaluate"),
    ]:
        message = cli_error(capsys, main, argv, prog)
        assert message.startswith(f"{config} is corrupt"), message
        gc.collect()


# --- no unrestricted unpickling in the package ---------------------------------------------
UNPICKLERS = {  # calls that unpickle whatever a file holds
    *(f"{m}.{f}" for m in ("pickle", "_pickle", "cloudpickle", "dill") for f in ("load", "loads")),
    "pickle.Unpickler",
    "marshal.load",
    "marshal.loads",
    "shelve.open",
    "joblib.load",
    "pandas.read_pickle",
    "yaml.unsafe_load",
    "yaml.full_load",
    "yaml.load_all",
    "torch.serialization.add_safe_globals",  # allowlisting widens every later torch.load
}
SAFE_YAML_LOADERS = {"yaml.SafeLoader", "yaml.CSafeLoader", "yaml.BaseLoader"}


def unsafe_loads(source: str) -> list[str]:
    """The calls in `source` that could run code from what they read: an unpickler, a
    `torch.load` without `weights_only=True`, a `yaml.load` whose Loader is not YAML's
    safe loader or a class of `source` derived from it, `numpy.load(allow_pickle=True)`."""
    tree = ast.parse(source)
    names: dict[str, str] = {}  # local name -> what it was imported as
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update({a.asname or a.name: a.name for a in node.names})
        elif isinstance(node, ast.ImportFrom):
            names.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names})

    def dotted(node: ast.AST) -> str | None:
        if isinstance(node, ast.Name):
            return names.get(node.id, node.id)
        if isinstance(node, ast.Attribute):
            base = dotted(node.value)
            return None if base is None else f"{base}.{node.attr}"
        return None

    safe_loaders = set(SAFE_YAML_LOADERS)
    classes = [node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)]
    for _ in classes:  # derived classes, to any depth
        safe_loaders |= {c.name for c in classes if {dotted(b) for b in c.bases} & safe_loaders}

    def argument(call: ast.Call, name: str, position: int | None = None) -> object:
        """The value of argument `name` (or at `position`) if given as a constant, else
        None when it is absent and the argument's source when it is an expression."""
        given = [k.value for k in call.keywords if k.arg == name]
        if not given and position is not None and len(call.args) > position:
            given = [call.args[position]]
        if not given:
            return None
        node = given[0]
        return node.value if isinstance(node, ast.Constant) else dotted(node) or ast.unparse(node)

    found = []
    for call in (node for node in ast.walk(tree) if isinstance(node, ast.Call)):
        name = dotted(call.func)
        unsafe = (
            name in UNPICKLERS
            or (name == "torch.load" and argument(call, "weights_only") is not True)
            or (name == "yaml.load" and argument(call, "Loader", 1) not in safe_loaders)
            or (name == "numpy.load" and argument(call, "allow_pickle", 2) not in (None, False))
        )
        if unsafe:
            found.append(f"line {call.lineno}: {ast.unparse(call)}")
    return found


@pytest.mark.parametrize(
    "source",
    [
        "import torch\ntorch.load(path, weights_only=False)",
        "import torch\ntorch.load(path)",
        "from torch import load\nload(path, map_location='cpu')",
        "import pickle\npickle.load(f)",
        "from pickle import loads as undo\nundo(data)",
        "import yaml\nyaml.load(text, Loader=yaml.Loader)",
        "import yaml\nyaml.load(text)",
        "import yaml\nyaml.unsafe_load(text)",
        "import yaml\nclass L(yaml.FullLoader): pass\nyaml.load(text, L)",
        "import numpy as np\nnp.load(path, allow_pickle=True)",
    ],
)
def test_the_scan_finds_an_unrestricted_load(source):
    assert len(unsafe_loads(source)) == 1


def test_the_scan_passes_safe_loads():
    source = """
import numpy as np, torch, yaml
class Safe(yaml.SafeLoader): pass
class Safer(Safe): pass
torch.load(path, weights_only=True)
yaml.load(text, Loader=Safer)
yaml.safe_load(text)
np.load(path)
np.load(path, allow_pickle=False)
"""
    assert unsafe_loads(source) == []


def test_the_package_loads_nothing_unrestricted():
    """Nothing in torchrl_actionspaces/ or recipes/ reads a file in a way that can run
    code from it (config.py's YAML loader derives from yaml.SafeLoader)."""
    files = sorted((ROOT / "torchrl_actionspaces").rglob("*.py")) + sorted(
        (ROOT / "recipes").glob("*.py")
    )
    assert len(files) > 30
    found = {}
    for file in files:
        text = file.read_text()
        hits = unsafe_loads(text) + ["weights_only=False"] * ("weights_only=False" in text)
        if hits:
            found[str(file.relative_to(ROOT))] = hits
    assert found == {}


# --- exported actors -----------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_an_exported_actor_acts_as_its_checkpoint(trained, tmp_path, algorithm):
    """An actor exported from a run and rebuilt from its JSON and weights alone gives the
    checkpoint's policy's actions, bit for bit: its mean, and its draws from the same
    generator state; the JSON describes its architecture and bound."""
    run_dir = trained
    if algorithm == "sac":
        run_dir = tmp_path / "run"
        run("sac", run_dir, "total_frames=150", "window=2", "logger.backend=none")
    (agent,) = load_policies(run_dir)
    (path,) = export_actors(run_dir, tmp_path / "published")
    spec = json.loads(path.read_text())
    assert path.name == f"{algorithm}_hammer_impedance_seed0.json"
    assert (spec["algorithm"], spec["task"], spec["seed"]) == (algorithm, "hammer", 0)
    assert spec["frames"] == agent.frames and spec["config"]["hidden"] == 64
    obs, actions = 28, 6
    head = actions if algorithm == "ppo" else 2 * actions  # SAC: mu and log sigma
    assert spec["layer_sizes"] == [obs, 64, 64, head]
    assert spec["activation"] == {"ppo": "tanh", "sac": "relu"}[algorithm]
    low, high = torch.tensor(spec["action_low"]), torch.tensor(spec["action_high"])
    assert low.shape == high.shape == (actions,) and (high > low).all()
    assert torch.equal((high + low) / 2, agent.policy.mid.reshape(-1))
    assert torch.equal((high - low) / 2, agent.policy.half.reshape(-1))

    actor = load_actor(path)
    observation = 3 * torch.randn(16, obs)
    for deterministic in (True, False):
        torch.manual_seed(1)
        expected = agent.policy(observation, deterministic)
        torch.manual_seed(1)
        assert torch.equal(actor(observation, deterministic), expected)
    assert not torch.equal(actor(observation), actor(observation))  # the draws differ


def test_the_evaluate_command_loads_an_exported_actor(trained, tmp_path):
    """`evaluate ACTOR.json` scores the actor exactly as evaluating its run does (the same
    episodes, mean action) and writes its report beside the JSON, not into the run."""
    (path,) = export_actors(trained, tmp_path / "published")
    from_run = evaluate.evaluate(trained, 3, deterministic=True)
    assert evaluate.main([str(path), "--episodes", "3", "--deterministic"]) == 0
    report = json.loads(path.with_suffix(".eval.json").read_text())
    (policy,) = report["policies"]
    assert policy["scores"] == from_run["policies"][0]["scores"]
    assert policy["mean_score"] == from_run["policies"][0]["mean_score"]
    assert report["run_dir"] == str(path)
    with pytest.raises(FileNotFoundError, match="no exported actor"):
        evaluate.evaluate(tmp_path / "missing.json", 1)
    elsewhere = tmp_path / "reports" / "actor.json"  # --out: the report there, not beside it
    path.with_suffix(".eval.json").unlink()
    argv = [str(path), "--episodes", "3", "--deterministic", "--out", str(elsewhere)]
    assert evaluate.main(argv) == 0
    assert json.loads(elsewhere.read_text())["policies"][0]["scores"] == policy["scores"]
    assert not path.with_suffix(".eval.json").exists()
