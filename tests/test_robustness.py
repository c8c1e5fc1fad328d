"""The robustness grid (`torchrl_actionspaces.study.zero_shot`): each row reaches the world or
the controller it names, and an evaluation of an exported actor under the grid is what
the evaluator gives for the same actor and settings."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_beside import record

from torchrl_actionspaces.analysis import compensation as analysis_compensation
from torchrl_actionspaces.analysis import robustness as analysis_robustness
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.study import zero_shot as robustness
from torchrl_actionspaces.training.actors import FORMAT
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import evaluation_env

SCALE = np.linspace(0.1, 1.0, 28)  # hammering: 28 observation entries
BUDGET = 1_000_000  # steps per seed of the run records made here


def ppo_config(task: str, controller: str) -> dict:
    cfg = load_config(RECIPES / "ppo.yaml", [f"task={task}", f"controller={controller}"])
    return {**dict(cfg), "algorithm": "ppo"}


def random_actor(
    tmp_path: Path, task: str = "hammer", controller: str = "impedance", **env_settings
) -> Path:
    """An exported PPO actor with random weights (the format `export` writes)."""
    cfg = ppo_config(task, controller)
    cfg["env_settings"] = {**cfg["env_settings"], **env_settings}
    env = evaluation_env(cfg, "ppo", 1, 0)
    space = env.action_spec.space
    sizes = [env.observation_spec["observation"].shape[-1], 64, 64, env.action_spec.shape[-1]]
    torch.manual_seed(0)
    weights = {}
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        weights[f"mlp.{2 * i}.weight"] = 0.1 * torch.randn(n_out, n_in)
        weights[f"mlp.{2 * i}.bias"] = torch.zeros(n_out)
    weights["log_std"] = torch.zeros(sizes[-1])
    name = f"ppo_{task}_{controller}_seed0"
    spec = {
        "format": FORMAT, "algorithm": "ppo", "task": task, "controller": controller,
        "seed": 0, "frames": 0, "layer_sizes": sizes, "activation": "tanh",
        "action_low": space.low.reshape(-1).tolist(),
        "action_high": space.high.reshape(-1).tolist(), "weights": f"{name}.pt",
        "config": cfg, "distribution": "gaussian", "scale_min": 1e-3,
    }  # fmt: skip
    torch.save(weights, tmp_path / f"{name}.pt")
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize("name", list(robustness.PERTURBATIONS))
def test_each_perturbation_reaches_what_it_names(name):
    """The evaluation env built from a row's config: the controller's model masses, or
    the world's tool mass, friction, damping, actuator gain, delay or noise, as named;
    the other settings as nominal."""
    cfg = ppo_config("hammer", "impedance")
    env = evaluation_env(robustness.perturbed_config(cfg, name, SCALE), "ppo", 1, 0)
    nominal = evaluation_env(cfg, "ppo", 1, 0)
    base, controller = env.base_env, env.transform[0]
    tool = base.model.body("tool").id
    row = robustness.PERTURBATIONS[name]
    value = None if row is None else row[2]
    assert controller.mass_scale == (value if "model mass" in name else 1.0)
    added = base.model.body_mass[tool] - nominal.base_env.model.body_mass[tool]
    assert added == pytest.approx(1.0 if name == "payload 1 kg" else 0.0)
    friction = base.model.geom_friction[:, 0] / nominal.base_env.model.geom_friction[:, 0]
    np.testing.assert_allclose(friction, value if "friction" in name else 1.0)
    damping = base.model.dof_damping[:7] / nominal.base_env.model.dof_damping[:7]
    np.testing.assert_allclose(damping, value if "damping" in name else 1.0)
    gain = base.model.actuator_gainprm[:7, 0]
    np.testing.assert_allclose(gain, value if "gain" in name else 1.0)
    assert (base._delay is not None) == ("delay" in name)
    if "noise" in name:
        np.testing.assert_allclose(base._noise_std, value * SCALE)
    else:
        assert base._noise_std is None


def test_the_grid_evaluation_matches_the_evaluator_and_measures_the_noise_scale(tmp_path):
    """Two episodes per row: the nominal row's scores are those `evaluate_policy` gives
    the same actor with its own config; the observation scale is the std of the nominal
    observations, entry by entry; a noisy row's scores come from the noisy env."""
    actor = random_actor(tmp_path)
    out = tmp_path / "out"
    names = ["nominal", "model mass x0.8", "observation noise 5%"]
    results = robustness.evaluate_grid([actor], out, 2, names)
    entry = json.loads((out / actor.name).read_text())
    assert entry == results[actor.name] and list(entry["perturbations"]) == names
    direct, _ = robustness.evaluate_policy(robustness.loaded_actor(actor), 2, deterministic=True)
    task, seen, _ = robustness.nominal_observations(actor, 2)
    assert [round(s, 4) for s in direct["scores"]] == entry["perturbations"]["nominal"]["scores"]
    pooled = json.loads((out / robustness.SCALE_FILE).read_text())[task]
    assert pooled["actors"] == [actor.name] and pooled["episodes"] == 2
    scale = pooled["std"]
    np.testing.assert_allclose(scale, seen.double().std(0).numpy())
    assert len(seen) == 2 * 30 and min(scale) >= 0 and max(scale) > 0  # 2 worlds x 30 steps
    cfg = robustness.perturbed_config(json.loads(actor.read_text())["config"], names[2], scale)
    noisy, _ = robustness.evaluate_policy(
        robustness.loaded_actor(actor, cfg), 2, deterministic=True
    )
    assert [round(s, 4) for s in noisy["scores"]] == entry["perturbations"][names[2]]["scores"]


def test_an_interrupted_grid_resumes_and_a_changed_pool_starts_its_task_again(
    tmp_path, monkeypatch
):
    """A rerun evaluates only the actor whose file is missing (its nominal row rerun from
    the kept scale gives the same scores); a new actor of the task changes the pooled
    scale, so every actor of that task is evaluated again."""
    first = random_actor(tmp_path)
    second = random_actor(tmp_path, controller="torque")
    out = tmp_path / "out"
    names = ["nominal", "observation noise 5%"]
    full = robustness.evaluate_grid([first, second], out, 2, names)
    (out / second.name).unlink()
    evaluated = []
    real = robustness.evaluate_actor
    monkeypatch.setattr(
        robustness, "evaluate_actor", lambda path, *a: evaluated.append(path.name) or real(path, *a)
    )
    again = robustness.evaluate_grid([first, second], out, 2, names)
    assert evaluated == [second.name] and again == full
    third = random_actor(tmp_path, controller="joint_pd")
    robustness.evaluate_grid([first, second, third], out, 2, names)
    assert evaluated == [second.name, first.name, second.name, third.name]
    pooled = json.loads((out / robustness.SCALE_FILE).read_text())["hammer"]
    assert pooled["actors"] == [first.name, second.name, third.name]


def test_perturbations_are_named_with_the_grid_as_one_word():
    """"grid" stands for the study's grid, in its order; the damping columns follow it;
    a name given twice counts once; an unknown name is one error listing the valid."""
    names = robustness.perturbation_names("grid, joint damping x0.5,joint damping x0.75,nominal")
    assert names == [*robustness.GRID, "joint damping x0.5", "joint damping x0.75"]
    assert robustness.perturbation_names("joint damping x0.5,nominal") == [
        "joint damping x0.5",
        "nominal",
    ]
    with pytest.raises(InputError, match="valid: grid, nominal"):
        robustness.perturbation_names("grid,joint damping x0.1")


def test_a_given_scale_is_the_noise_scale_and_no_noise_needs_no_scale(tmp_path, monkeypatch):
    """With `given_scales` the noisy row's scores are those of the noise at the given
    scale (not one pooled from these actors), and the given scale is written beside the
    evaluations; rows without noise pool nothing and write no scale."""
    actor = random_actor(tmp_path)
    given = {"hammer": {"episodes": 100, "actors": ["other"], "std": (3 * SCALE).tolist()}}
    names = ["nominal", "observation noise 5%"]
    out = tmp_path / "given"
    entry = robustness.evaluate_grid([actor], out, 2, names, given)[actor.name]
    assert json.loads((out / robustness.SCALE_FILE).read_text()) == given
    cfg = robustness.perturbed_config(json.loads(actor.read_text())["config"], names[1], 3 * SCALE)
    noisy, _ = robustness.evaluate_policy(
        robustness.loaded_actor(actor, cfg), 2, deterministic=True
    )
    assert [round(s, 4) for s in noisy["scores"]] == entry["perturbations"][names[1]]["scores"]
    monkeypatch.setattr(robustness, "pool_scale", lambda *a: pytest.fail("pooled a scale"))
    plain = tmp_path / "plain"
    robustness.evaluate_grid([actor], plain, 2, ["nominal", "joint damping x0.5"])
    assert not (plain / robustness.SCALE_FILE).exists()
    with pytest.raises(InputError, match="no 'hammer'"):
        robustness.evaluate_grid([actor], tmp_path / "none", 2, names, {"peg_insertion": {}})


def test_an_unknown_perturbation_and_a_missing_scale_are_refused():
    cfg = ppo_config("hammer", "impedance")
    with pytest.raises(KeyError, match="valid"):
        robustness.perturbed_config(cfg, "gravity x2")
    with pytest.raises(ValueError, match="observation scale"):
        robustness.perturbed_config(cfg, "observation noise 1%")


def evaluation(task: str, controller: str, seed: int, scores: dict[str, float]) -> dict:
    """An evaluation JSON as `evaluate_grid` writes it, with these mean scores."""
    return {
        "actor": f"ppo_{task}_{controller}_seed{seed}.json", "algorithm": "ppo", "task": task,
        "controller": controller, "seed": seed, "episodes": 2,
        "perturbations": {
            name: {"mean_score": value, "unstable_episodes": 0, "scores": [value, value]}
            for name, value in scores.items()
        },
    }  # fmt: skip


def test_the_results_are_each_seeds_ratio_to_nominal_averaged_over_seeds(tmp_path):
    """Seeds scoring 0.9/1.0, 0.6/0.8 and 0.5/1.0 (perturbed/nominal) give the mean
    ratio (0.9 + 0.75 + 0.5) / 3 with an interval around it, bold when it lies below 1;
    nominal reads 1.00 [1.00, 1.00]; the figure is written, the same bytes twice."""
    study = tmp_path / "study"
    evals = study / "evaluations"
    evals.mkdir(parents=True)
    record(study / "nominal", "ppo/hammer/impedance", 0, BUDGET, w100=100_000)
    pairs = [(0.9, 1.0), (0.6, 0.8), (0.5, 1.0)]
    for seed, (perturbed, nominal) in enumerate(pairs):
        for controller in ("impedance", "torque"):
            scores = {"nominal": nominal, "payload 1 kg": perturbed}
            entry = evaluation("hammer", controller, seed, scores)
            (evals / entry["actor"]).write_text(json.dumps(entry))
    written = analysis_robustness.write_results(study, tmp_path / "out")
    table = (tmp_path / "out" / "robustness_hammer.md").read_text()
    (row,) = [line for line in table.splitlines() if line.startswith("| impedance")]
    nominal, payload = row.split(" | ")[1:3]
    assert row.startswith("| impedance (3) | ") and nominal == "1.00 [1.00, 1.00]"
    mean = np.mean([p / n for p, n in pairs])
    assert payload.startswith(f"**{mean:.2f} [")  # every seed's ratio is below 1
    low, high = (float(x) for x in payload.strip("* |").split("[")[1].rstrip("]").split(", "))
    assert low < mean < high < 1
    figure = tmp_path / "out" / "robustness_hammer.png"
    first = figure.read_bytes()
    analysis_robustness.write_results(study, tmp_path / "out")
    assert figure in written and figure.read_bytes() == first


def test_the_command_evaluates_the_named_tasks_only(tmp_path):
    """`--tasks` keeps the named tasks' actors; a task with no actor is an error."""
    random_actor(tmp_path)
    out = tmp_path / "out"
    with pytest.raises(MissingInputError, match="peg_insertion"):
        robustness.main([str(tmp_path), "--out", str(out), "--tasks", "peg_insertion"])
    assert not out.exists()


def test_the_model_error_table_puts_each_mass_beside_nominal(tmp_path):
    """Impedance reaching at 0.1/0.2/0.3M nominal and 0.2/0.4/never with masses x0.8
    reads median 0.20M, 3/3, and 0.40M, 2/3, x2.00; joint PD has no mass rows ('-'); a
    seed missing where another cell has it is reported; no nominal records is an error."""
    study = tmp_path / "study"
    for seed, (nominal, wrong) in enumerate(
        [(100_000, 200_000), (200_000, 400_000), (300_000, None)]
    ):
        record(study / "nominal", "ppo/hammer/impedance", seed, BUDGET, w100=nominal)
        record(study / "mass_0.8", "ppo/hammer/impedance", seed, BUDGET, w100=wrong)
        record(study / "nominal", "ppo/hammer/joint_pd", seed, BUDGET, w100=nominal)
    record(study / "mass_1.25", "ppo/hammer/impedance", 0, BUDGET, w100=150_000)
    for seed in (0, 1):
        record(study / "mass_1.25", "ppo/hammer/inverse_dynamics", seed, BUDGET, w100=150_000)
    written = analysis_robustness.write_results(study, tmp_path / "out")
    table = (tmp_path / "out" / "model_error.md").read_text()
    assert written == [tmp_path / "out" / "model_error.md"]
    header, _, impedance, joint_pd = table.splitlines()[:4]
    assert header == "| task | action space | nominal | model mass x0.8 | model mass x1.25 |"
    cells = impedance.split(" | ")
    assert cells[2].startswith("0.20 [") and cells[2].endswith("(3), 3/3 reached")
    assert cells[3].startswith("0.40 [") and cells[3].endswith("(3), 2/3 reached x2.00")
    assert cells[4].startswith("0.15 [") and "1/1 reached x0.75" in cells[4]
    assert joint_pd.endswith("| - | - |")
    assert "- 1.25: missing: ppo/hammer/impedance/seed1" in table
    with pytest.raises(MissingInputError, match="nominal"):
        analysis_robustness.write_results(tmp_path / "empty", tmp_path / "out")


def test_the_committed_tables_are_what_the_committed_records_give(tmp_path, monkeypatch):
    """The robustness page's command gives the committed tables byte for byte (the same
    set of tables), and the page shows every row of each."""
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    study = Path("docs/results/robustness")
    written = analysis_robustness.write_results(study, tmp_path, figures=False)
    committed = sorted(p.name for p in (study / "analysis").glob("*.md"))
    assert sorted(p.name for p in written) == committed
    page = (study / "README.md").read_text()
    for path in written:
        text = path.read_text()
        assert text == (study / "analysis" / path.name).read_text()
        assert all(line in page for line in text.splitlines() if line.startswith("|"))


def test_actors_observing_fewer_entries_share_the_pooled_scale_of_those_entries(tmp_path):
    """Peg insertion with impedance without the joint terms (15 entries, as released) and
    with torque (29): each of the last 15 entries' scale is pooled over both actors'
    observations, the first 14 over torque's alone, and the impedance actor's noise is
    the last 15 of it; a shorter layout not from observe_joints=False is refused."""
    short = random_actor(tmp_path, "peg_insertion", "impedance", observe_joints=False)
    full = random_actor(tmp_path, "peg_insertion", "torque")
    out = tmp_path / "out"
    robustness.evaluate_grid([short, full], out, 2, ["nominal", "observation noise 5%"])
    (_, seen_short, _), (_, seen_full, _) = (
        robustness.nominal_observations(path, 2) for path in (short, full)
    )
    assert seen_short.shape[1] == 15 and seen_full.shape[1] == 29
    scale = np.array(json.loads((out / robustness.SCALE_FILE).read_text())["peg_insertion"]["std"])
    np.testing.assert_allclose(scale[:14], seen_full[:, :14].double().std(0).numpy())
    pooled = torch.cat([seen_full[:, 14:], seen_short]).double().std(0).numpy()
    np.testing.assert_allclose(scale[14:], pooled)
    cfg = robustness.perturbed_config(
        json.loads(short.read_text())["config"], "observation noise 5%", scale[14:]
    )
    noisy, _ = robustness.evaluate_policy(
        robustness.loaded_actor(short, cfg), 2, deterministic=True
    )
    entry = json.loads((out / short.name).read_text())["perturbations"]["observation noise 5%"]
    assert [round(s, 4) for s in noisy["scores"]] == entry["scores"]
    with pytest.raises(InputError, match="cannot be pooled"):
        robustness.check_layouts(
            "peg_insertion", [({"env_settings": {}}, 15), ({"env_settings": {}}, 29)]
        )


def test_the_compensation_trade_puts_steps_beside_the_score_kept_and_recommends(tmp_path):
    """Impedance reaching at 0.1/0.2/0.3M with the released compensation and diverging
    at joint damping x0.5 (score kept 0, every episode unstable) does not survive; built
    rigid-body it reaches at 0.2/0.3/0.4M (x1.50) and keeps 0.95-1.01 of its score, so it
    is recommended, with torque (0.3/0.4/0.5M, kept 1.00) not told apart from it."""
    study = tmp_path / "study"
    steps = {("nominal", "impedance"): (1, 2, 3), ("nominal", "torque"): (3, 4, 5),
             ("rigid_body", "impedance"): (2, 3, 4)}  # fmt: skip
    for (folder, controller), values in steps.items():
        for seed, value in enumerate(values):
            record(study / folder, f"ppo/hammer/{controller}", seed, BUDGET, w100=value * 100_000)
    kept = {
        ("evaluations", "impedance"): {"joint damping x2": 0.9},
        ("evaluations", "torque"): {"joint damping x2": 0.5},
        ("evaluations_damping", "impedance"): {"joint damping x0.5": 0.0,
                                               "joint damping x0.75": 0.0},
        ("evaluations_damping", "torque"): {"joint damping x0.5": 1.0, "joint damping x0.75": 1.0},
        ("evaluations_rigid_body", "impedance"): {"joint damping x0.5": 0.98,
                                                  "joint damping x0.75": 1.0,
                                                  "joint damping x2": 1.0},
    }  # fmt: skip
    for (folder, controller), scores in kept.items():
        (study / folder).mkdir(parents=True, exist_ok=True)
        for seed in range(3):
            wobble = {n: v * (1 + 0.035 * (seed - 1)) for n, v in scores.items()}
            entry = evaluation("hammer", controller, seed, {"nominal": 1.0, **wobble})
            if scores.get("joint damping x0.5") == 0.0:  # diverged: both episodes
                entry["perturbations"]["joint damping x0.5"]["unstable_episodes"] = 2
            (study / folder / entry["actor"]).write_text(json.dumps(entry))
    out = tmp_path / "out"
    written = analysis_compensation.write_results(study, out)
    assert written == [out / "compensation_hammer.md", out / "robustness_rigid_body_hammer.md"]
    lines = (out / "compensation_hammer.md").read_text().splitlines()
    rows = {tuple(line.split(" | ")[:2]): line.split(" | ") for line in lines[2:5]}
    full, rigid = rows[("| impedance", "full")], rows[("| impedance", "rigid body")]
    torque = rows[("| torque", "-")]
    assert full[2].startswith("0.20 [") and full[4].startswith("**0.00 [") and full[5] == "6/6"
    assert rigid[2].startswith("0.30 [") and rigid[2].endswith("(3) x1.50") and rigid[5] == "0/6"
    assert rigid[4].startswith("0.98 [") and not rigid[4].startswith("**")
    assert torque[7].rstrip(" |").startswith("**0.50 [")  # x2 hurts torque here
    assert lines[-1] == (
        "Recommended (the fastest that survives joint damping x0.5 and x0.75): impedance "
        "(rigid body), 0.30M steps; not told apart from it: torque."
    )
    grid = (out / "robustness_rigid_body_hammer.md").read_text().splitlines()[0]
    columns = "nominal | joint damping x2 | joint damping x0.5 | joint damping x0.75"
    assert grid == f"| hammer | {columns} |"


def test_the_committed_compensation_tables_are_what_the_committed_records_give(
    tmp_path, monkeypatch
):
    """compensation.md's command gives its committed tables byte for byte (the same set),
    and the page shows every row of each."""
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    study = Path("docs/results/robustness")
    written = analysis_compensation.write_results(study, tmp_path)
    committed = study / "analysis" / "compensation"
    assert sorted(p.name for p in written) == sorted(p.name for p in committed.glob("*.md"))
    page = (study / "compensation.md").read_text()
    for path in written:
        text = path.read_text()
        assert text == (committed / path.name).read_text()
        assert all(line in page for line in text.splitlines() if line.startswith("|"))
