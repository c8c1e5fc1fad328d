"""`evaluate` on short trained runs: eval.json, its scores, the video."""

import json

import imageio.v2 as imageio
import pytest
import torch
from tensordict.nn import TensorDictModule
from test_recipes import SMALL, recipe, run

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.tools.evaluate import evaluate, main
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.training.trained import load_policies

SHORT = {
    "ppo": ["task=pushing", "controller=impedance", "frames_per_batch=256", "total_frames=512"],
    "sac": ["task=hammer", "controller=torque", "total_frames=150", "window=2"],
    "td3": ["task=pushing", "controller=impedance", "total_frames=150", "window=2"],
    "crossq": ["task=peg_insertion", "controller=joint_pd", "total_frames=150", "window=2"],
}


def rollout_of(agent, episodes: int, seed: int, deterministic: bool):
    """The same episodes through TorchRL's own env.rollout: final metric and return."""
    cfg = {**agent.cfg, "obs_norm": False, "seed": seed, "num_envs": episodes}
    env = make_training_env(cfg, agent.algorithm, seeds=[seed])
    steps = env.base_env.episode_substeps // 10
    actor = TensorDictModule(
        lambda obs: agent.policy(obs, deterministic), in_keys=["observation"], out_keys=["action"]
    )
    torch.manual_seed(seed)
    data = env.rollout(steps, actor, break_when_any_done=False)
    return data["next", "metric"][:, -1, 0].tolist(), data["next", "episode_reward"][:, -1, 0]


@pytest.mark.parametrize("algorithm", ["ppo", "sac", "td3", "crossq"])
def test_evaluate_reports_the_episodes_it_ran(tmp_path, algorithm):
    """eval.json holds one score per episode, each the task metric at that episode's end
    (as TorchRL's rollout of the same seeded episodes gives it), their mean and a
    bootstrap interval around it; the video has one frame per step plus the start."""
    run(algorithm, tmp_path, *SHORT[algorithm])
    (agent,) = load_policies(tmp_path)
    checkpoint = next((tmp_path / "seed0" / "checkpoints").glob("ckpt_*.pt"))
    state = torch.load(checkpoint, weights_only=True)
    for name, param in agent.policy.agents.state_dict().items():  # trained, not a fresh init
        one = param[0] if param.dim() else param  # (an update count is every agent's)
        assert torch.equal(one, state["agents"][name]), name

    deterministic = algorithm == "sac"  # PPO's episodes with the policy's noise, and a video
    video = tmp_path / "eval" / "episodes.mp4"
    argv = [str(tmp_path), "--episodes", "3", "--seed", "5"]
    if deterministic:
        argv += ["--deterministic"]
    else:
        argv += [
            "--video",
            str(video),
            "--video-episodes",
            "2",
            "--width",
            "160",
            "--height",
            "128",
        ]
    assert main(argv) == 0

    report = json.loads((tmp_path / "eval.json").read_text())
    assert report["episodes"] == 3 and report["deterministic"] == deterministic
    (result,) = report["policies"]
    assert result["algorithm"] == algorithm and result["frames"] == state["frames"]
    assert len(result["scores"]) == len(result["returns"]) == 3
    scores, returns = rollout_of(agent, 3, 5, deterministic)
    assert result["scores"] == pytest.approx(scores, abs=1e-6)
    assert result["returns"] == pytest.approx(returns.tolist(), rel=1e-5)
    if not deterministic:  # the policy's noise makes episodes differ: the check has teeth
        assert returns.unique().numel() == 3
        # (and their scores, where a short run already scores: not so on peg insertion)
        assert len(set(scores)) == 3 or agent.cfg["task"] == "peg_insertion"
    assert result["mean_score"] == pytest.approx(sum(scores) / 3, abs=1e-6)
    low, high = result["ci95"]
    assert min(scores) - 1e-9 <= low <= result["mean_score"] <= high <= max(scores) + 1e-9

    steps = {"pushing": 20, "peg_insertion": 20, "hammer": 30}[agent.cfg["task"]]  # 2 s, 3 s
    assert result["lengths"] == [steps] * 3  # none ended early by divergence
    if deterministic:
        return
    expected_frames = 2 * (steps + 1)
    assert result["video_frames"] == expected_frames
    with imageio.get_reader(video) as reader:
        assert reader.count_frames() == expected_frames
        assert reader.get_data(0).shape == (128, 160, 3)
    assert video.with_suffix(".gif").stat().st_size > 0


def test_evaluate_takes_each_seed_of_a_multi_seed_directory(tmp_path):
    """A directory of seed<k>/ runs is evaluated seed by seed, in one eval.json."""
    recipe("sac").main([*SMALL["sac"], f"output_dir={tmp_path}", *SHORT["sac"], "seeds=0,1"])
    report = evaluate(tmp_path, episodes=2, deterministic=True)
    assert [r["seed"] for r in report["policies"]] == [0, 1]
    assert all(len(r["scores"]) == 2 for r in report["policies"])
    assert json.loads((tmp_path / "eval.json").read_text()) == report


def test_evaluate_rejects_bad_input(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        evaluate(tmp_path)
    with pytest.raises(ValueError, match="episodes must be positive"):
        evaluate(tmp_path, episodes=0)
    with pytest.raises(ValueError, match=r"\.mp4"):
        evaluate(tmp_path, video=tmp_path / "v.avi")


def test_a_loaded_policy_maps_an_observation_to_an_action_in_its_own_env(tmp_path):
    """What load_policies returns is called as observation -> action, and builds the env
    it was trained on (`make_env`): here pushing with the released 6-number observation,
    which a default pushing env (26 numbers) would not give. An observation of another
    size is bad input that says how to get the right env."""
    run("ppo", tmp_path, *SHORT["ppo"], "task=pushing", "env_settings.observation=tip_velocity")
    (agent,) = load_policies(tmp_path)
    env = agent.make_env(num_envs=3, seed=1)
    assert env.base_env.observation_size == 6 and env.batch_size == (3,)
    td = env.reset()
    action = agent(td["observation"], deterministic=True)
    assert action.shape == (3, 6)
    assert torch.equal(action, agent.policy(td["observation"], True))
    td = env.step(td.set("action", agent(td["observation"])))
    assert torch.isfinite(td["next", "observation"]).all()
    with pytest.raises(InputError, match=r"6 numbers.*make_env\(\)"):
        agent(torch.zeros(3, 26))
