"""An algorithm is one registry entry: a toy algorithm registered here (a deterministic
tanh actor on SAC's networks) is found by the sweep's plan and the study's budgets, the
controllers' defaults, evaluation, export and the analysis; an unregistered name is
refused wherever a name comes in."""

import dataclasses
import json
import shutil

import pytest
import torch
from test_recipes import run

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.__main__ import main as analysis_main
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import controller_defaults, default_reward_scale
from torchrl_actionspaces.study import sweep
from torchrl_actionspaces.tools.export import export_actors
from torchrl_actionspaces.training.actors import load_actor
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import make_env
from torchrl_actionspaces.training.trained import evaluate_policy, load_policies


def _toy_act(agents, obs, deterministic):
    """tanh(mu) whether or not asked for a draw: a deterministic actor."""
    return torch.tanh(agents.policy_params(obs)[0])


def _toy_actor(agents):
    """SAC's actor, with a log-std range of its own (the mark of this entry's export)."""
    return agents.policy, {"distribution": "tanh_gaussian", "log_std_range": [-3.0, 1.0]}, {}


@pytest.fixture
def toy(tmp_path):
    """The toy algorithm, registered for the test only: its recipe is a copy of SAC's
    (file and settings) under tmp_path."""
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    sac = registry.algorithm("sac")
    shutil.copy(sac.recipe, recipes / "toy.py")
    shutil.copy(sac.config, recipes / "toy.yaml")
    entry = registry.register_algorithm(
        dataclasses.replace(
            sac,
            name="toy",
            label="Toy",
            recipe=recipes / "toy.py",
            act=_toy_act,
            actor=_toy_actor,
            study_frames=1234,
            reward_scale=lambda task: 7.0,
            paper_order=None,
        )
    )
    yield entry
    registry.unregister_algorithm("toy")


def test_a_registered_algorithm_is_in_the_sweeps_plan_but_not_the_study(toy, tmp_path, capsys):
    cell = ["--root", str(tmp_path / "sweep"), "--tasks", "hammer", "--controllers", "torque"]
    assert sweep.main([*cell, "--algorithms", "toy", "--seeds", "0", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "fresh   toy/hammer/torque/seeds 0" in out
    assert f"{toy.recipe} task=hammer controller=torque" in out  # its own recipe runs it
    assert sweep.main([*cell, "--algorithms", "toy", "--study", "--dry-run"]) == 0
    assert "total_frames=1234 " in capsys.readouterr().out  # its budget in a study
    assert sweep.main([*cell, "--dry-run"]) == 0  # the paper's algorithms by default
    out = capsys.readouterr().out
    assert "toy/" not in out and "ppo/hammer/torque" in out and "sac/hammer/torque" in out


def test_a_registered_algorithm_gets_its_familys_defaults_and_its_own_rules(toy):
    assert controller_defaults("inverse_dynamics", "toy") == controller_defaults(
        "inverse_dynamics", "sac"
    )
    assert make_env("hammer", "torque", algorithm="toy").transform.bound[0] == 2.73
    assert default_reward_scale("hammer", "toy") == 7.0
    # released as SAC: the profiles give it SAC's released rows and corrections
    recipe = toy.config
    for profile in ("released", "reproduction"):
        argv = ["task=peg_insertion", "controller=torque", f"profile={profile}"]
        ours = load_config(recipe, argv, algorithm="toy")
        assert ours == load_config(registry.algorithm("sac").config, argv, algorithm="sac")


def test_a_registered_algorithm_is_evaluated_and_exported_by_its_entry(toy, tmp_path):
    """A short SAC run relabelled as the toy's: evaluation acts with the toy's `act`
    (deterministic even when asked for draws, which SAC's is not) and export writes the
    toy's actor, which acts as the loaded policy does."""
    out = tmp_path / "run"
    run("sac", out, "task=hammer", "controller=torque", "total_frames=150", "window=2")
    for name in ("config.yaml", "summary.json"):
        path = out / "seed0" / name
        path.write_text(path.read_text().replace("algorithm: sac", "algorithm: toy"))
        path.write_text(path.read_text().replace('"algorithm": "sac"', '"algorithm": "toy"'))
    (agent,) = load_policies(out)
    assert agent.algorithm == "toy" and agent.policy.entry is toy
    obs = torch.randn(5, 28)
    torch.manual_seed(0)
    drawn = agent.policy(obs, deterministic=False)
    assert torch.equal(drawn, agent.policy(obs, deterministic=True))
    result, _ = evaluate_policy(agent, 2, seed=3, deterministic=False)
    assert result["algorithm"] == "toy" and len(result["scores"]) == 2

    (path,) = export_actors(out, tmp_path / "actors")
    spec = json.loads(path.read_text())
    assert path.name == "toy_hammer_torque_seed0.json" and spec["log_std_range"] == [-3.0, 1.0]
    exported = load_actor(path)(obs, deterministic=True)
    torch.testing.assert_close(exported, drawn, rtol=0, atol=1e-6)

    analysis = tmp_path / "analysis"
    assert analysis_main([str(out), "--out", str(analysis), "--no-figures"]) == 0
    assert "Toy, hammering" in (analysis / "table.md").read_text()


def test_an_unregistered_algorithm_is_refused():
    for call in (
        lambda: registry.algorithm("td9"),
        lambda: controller_defaults("torque", "td9"),
        lambda: make_env("hammer", "torque", algorithm="td9"),
        lambda: sweep.main(["--algorithms", "td9", "--dry-run"]),
    ):
        with pytest.raises((InputError, SystemExit)):
            call()
    with pytest.raises(InputError, match="unknown algorithm 'td9'; valid algorithms: ppo, sac"):
        registry.algorithm("td9")


def test_the_registry_refuses_an_incomplete_algorithm(tmp_path):
    sac = registry.algorithm("sac")
    with pytest.raises(InputError, match="registered already"):
        registry.register_algorithm(sac)
    with pytest.raises(InputError, match="family 'beta'"):
        registry.register_algorithm(dataclasses.replace(sac, name="b", family="beta"))
    with pytest.raises(InputError, match="no recipe"):
        registry.register_algorithm(dataclasses.replace(sac, name="b", recipe=tmp_path / "b.py"))
    with pytest.raises(InputError, match="released_as 'a2c'"):
        registry.register_algorithm(dataclasses.replace(sac, name="b", released_as="a2c"))
    assert "b" not in registry.ALGORITHMS


def test_no_library_module_names_an_algorithm():
    """Outside the registry, the recipes and the profiles (the released experiment's
    record of its PPO and SAC settings), no library module or tool but the SAC
    checkpoints' diagnosis names an algorithm in code."""
    import ast
    from pathlib import Path

    package = Path(registry.__file__).parent
    allowed = {"registry.py", "profiles.py", "sac_checkpoints.py"}
    names = set(registry.ALGORITHMS)
    found = []
    for path in package.rglob("*.py"):
        relative = path.relative_to(package)
        if relative.name in allowed or relative.parts[0] in ("recipes", "study", "analysis"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in names:
                found.append(f"{relative}:{node.lineno} {node.value!r}")
    assert not found, found
