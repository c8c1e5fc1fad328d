"""What a SAC peg-insertion run's checkpoints hold: its policy, critic and replay buffer
at each checkpoint, beside the run's rolling score.

    python -m torchrl_actionspaces.tools.sac_checkpoints RUN_DIR ARCHIVE_DIR --out DIR \
        [--episodes 50] [--eval-seed 10000]

RUN_DIR is one seed's run directory (config.yaml, episodes.csv) of a one-world run
(`num_envs=1`); ARCHIVE_DIR holds its checkpoints `ckpt_<frames>.pt` (the recipe keeps
the last two; an archive keeps every one). Per checkpoint (`CheckpointRow`'s columns):

- the policy on `episodes` evaluation episodes (the worlds of `make.evaluation_env`
  seeded `eval_seed`, the policy's noise from torch's generator seeded the same, as
  `trained.evaluate_policy` runs them): the success rate of the mean action tanh(mu)
  and of the sampled policy; the episodes the mean action solves here and did not at
  the previous checkpoint, and the reverse (`gained`, `lost`); the median closest
  approach of the tip to the hole bottom in its failed episodes; the RMS change of the
  mean action at the start states since the previous checkpoint (normalised units);
- alpha, and the entropy estimate -mean log pi(a~|s), one draw a~ at each buffer state;
- the buffer. An episode ends at a terminal transition or where a transition's next
  observation is not the next transition's observation (a reset), and succeeded when its
  last next observation has the tip within 1 cm of the hole bottom (the observation's
  hole_base - peg_tip, whose norm is that of any frame): the task's score, which this
  reproduces exactly. A state is inserted when its observation has the tip within 1 cm.
  `success`: the fraction of the transitions of finished episodes that are from
  successful ones, also over the oldest and the newest quarter of the buffer; the
  median final tip distance of its failed episodes. Age: transitions stored since
  (environment steps with one world and none left out as unstable): the oldest, and the
  median over successful and over failed episodes' transitions;
- the critic on the buffer: Q1, Q2 at the stored (s, a), V(s) and G (the discounted
  return that followed within its episode) over inserted and over not inserted states;
  |Q1(s, a) - (r + gamma (1 - terminated) V'(s'))| at episodes' last and other steps;
- the critic at probes: the evaluation episodes' start states and, in each of their
  holes, the peg aligned on the axis at rest with its tip 30 mm (halfway in) and 5 mm
  (inserted) above the bottom: V, and Q1 at the mean action; at the start states, G of
  the mean action's episodes, its correlation with Q1 over the start states, and the
  difference of each between the start states it solves and the others (`q1_gap`,
  `g_gap`: how well the critic tells the episodes that succeed from those that fail).

Writes `sac_checkpoints.csv` (every column), `sac_checkpoints.md` (MARKDOWN_COLUMNS) and
`sac_checkpoints.png` (PANELS) to DIR.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import Tensor
from torchrl.envs.utils import step_mdp

from torchrl_actionspaces.algorithms.ensemble import stack_agents
from torchrl_actionspaces.algorithms.sac import SACAgents, squashed_sample
from torchrl_actionspaces.analysis.results import load_run
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.envs.peg_insertion import INWARD, SUCCESS_DISTANCE_M
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.training.make import evaluation_env
from torchrl_actionspaces.training.policy import Policy, single_agent
from torchrl_actionspaces.training.runs import load_checkpoint
from torchrl_actionspaces.training.trained import MAX_WORLDS

# where hole_base - peg_tip sits in the observation, by its size (with and without joints)
TIP_TO_HOLE_BASE = {29: slice(14, 17), 15: slice(0, 3)}
PROBE_HEIGHTS_M = {"halfway": 0.03, "inserted": 0.005}  # tip above the hole bottom
ENTROPY_SEED = 0  # the draws of the entropy estimate, the same at every checkpoint


@dataclass
class CheckpointRow:
    """One checkpoint's measurements (the module docstring says what each is)."""

    frames: int
    rolling: float  # rolling score of the run's `window` episodes at `frames`
    deterministic: float  # success rate of the mean action over the evaluation episodes
    sampled: float  # of the sampled policy
    lost: float  # evaluation episodes the mean action solved at the previous checkpoint, not here
    gained: float  # ... solved here, not at the previous checkpoint
    failed_deepest_cm: float  # median over failed mean-action episodes of the closest approach
    action_change: float  # RMS change of the mean action at the start states
    alpha: float
    entropy: float
    success: float  # buffer transitions from successful episodes
    success_oldest: float  # ... in the oldest quarter of the buffer
    success_newest: float  # ... in the newest quarter
    inserted: float  # buffer states with the tip within 1 cm of the bottom
    failed_end_cm: float  # median final tip distance of the buffer's failed episodes
    age_oldest: float  # transitions since the oldest was stored
    age_success: float  # median age of the transitions of successful episodes
    age_failure: float
    q1_inserted: float
    q1_not: float
    q2_inserted: float
    q2_not: float
    v_inserted: float
    v_not: float
    g_inserted: float
    g_not: float
    td_last: float  # mean |Q1 - (r + gamma (1 - terminated) V')| at episodes' last steps
    td_other: float  # ... at their other steps
    v_start: float
    v_halfway: float
    v_probe_inserted: float
    q1_start: float  # Q1 at the mean action
    q1_halfway: float
    q1_probe_inserted: float
    g_start: float  # mean discounted return of the mean action's evaluation episodes
    q1_g_corr: float  # correlation over the start states of Q1 at the mean action and G
    q1_gap: float  # mean Q1 at the start states the mean action solves minus at the others
    g_gap: float  # ... of G


@dataclass
class BufferContents:
    """A replay buffer's transitions in the order they were stored, oldest first."""

    observation: Tensor  # [n, obs]
    action: Tensor  # [n, A], normalised
    reward: Tensor  # [n]
    terminated: Tensor  # [n]
    next_observation: Tensor  # [n, obs]
    last: np.ndarray  # [n] bool: the last transition of its episode
    age: np.ndarray  # [n], 1 for the newest
    episode_success: np.ndarray  # [n] 1.0 or 0.0 for its episode, NaN while unfinished
    episode_end_m: np.ndarray  # [n] its episode's final tip distance (NaN: unfinished)
    inserted: np.ndarray  # [n] bool: the tip within 1 cm of the bottom at this state
    discounted_return: np.ndarray  # [n] G = r + gamma G' within its episode (NaN: unfinished)


@dataclass
class EvaluationEpisodes:
    """One episode per world of an evaluation env, from its seeded reset."""

    start: Tensor  # [n, obs] start observations
    score: np.ndarray  # [n] the task metric at the end
    discounted_return: np.ndarray  # [n] sum_t gamma^t r_t
    deepest_m: np.ndarray  # [n] the smallest tip distance to the hole bottom on the way


def tip_distance_m(observation: Tensor) -> Tensor:
    """|hole_base - peg_tip| (m) of peg-insertion observations [..., obs]."""
    size = observation.shape[-1]
    if size not in TIP_TO_HOLE_BASE:
        raise InputError(f"not a peg-insertion observation: {size} numbers")
    return observation[..., TIP_TO_HOLE_BASE[size]].norm(dim=-1)


def buffer_contents(state: dict, gamma: float) -> BufferContents:
    """One agent's replay buffer (its checkpointed `AgentReplayBuffer` slice: storage,
    cursor, size) in storage order, with each transition's episode outcome and return.
    An episode ends at a transition that is terminal or whose next observation is not
    the following transition's observation (the env was reset in between); the newest
    transition's episode is unfinished unless it is terminal."""
    storage, size = state["storage"], int(state["size"])
    capacity = len(storage["reward"])
    order = torch.arange(size)
    if size == capacity:  # full: the oldest is where the next write goes
        order = (order + int(state["cursor"])) % capacity
    column = {key: value[order] for key, value in storage.items()}
    last = column["terminated"].numpy() > 0.5
    last[:-1] |= (column["next_observation"][:-1] != column["observation"][1:]).any(-1).numpy()
    reward = column["reward"].double().numpy()
    end_m = tip_distance_m(column["next_observation"]).double().numpy()
    episode_end = np.full(size, np.nan)
    returns = np.full(size, np.nan)
    following, end = np.nan, np.nan  # the episode after the newest transition is unfinished
    for i in range(size - 1, -1, -1):
        if last[i]:
            following, end = 0.0, end_m[i]
        following = reward[i] + gamma * following
        returns[i], episode_end[i] = following, end
    success = np.where(np.isnan(episode_end), np.nan, episode_end < SUCCESS_DISTANCE_M)
    return BufferContents(
        observation=column["observation"],
        action=column["action"],
        reward=column["reward"],
        terminated=column["terminated"],
        next_observation=column["next_observation"],
        last=last,
        age=np.arange(size, 0, -1),
        episode_success=success.astype(np.float64),
        episode_end_m=episode_end,
        inserted=tip_distance_m(column["observation"]).numpy() < SUCCESS_DISTANCE_M,
        discounted_return=returns,
    )


def probe_states(env, heights_m: dict[str, float]) -> dict[str, Tensor]:
    """Observations [n, obs] in each world of a reset peg-insertion `env`: "start" (its
    start state), and for each name in `heights_m` the peg aligned on the hole axis at
    rest with its tip that far above the hole bottom (m). Leaves the worlds there."""
    base = env.base_env
    probes = {"start": env.reset().get("observation").clone()}
    hole_base = base.model.site("hole_base").id
    start_q = base.qpos[:, :NUM_JOINTS].copy()
    for name, height in heights_m.items():
        for i in range(base.num_envs):
            hole_mat = base.site_mat(hole_base)[i] @ INWARD
            q = base.aligned_pose_ik(base.hole_pos[i], hole_mat, height, start_q[i])
            if q is None:
                raise RuntimeError(f"no IK solution {height} m above hole {i}'s bottom")
            base.qpos[i, :NUM_JOINTS] = q
            base.qvel[i] = 0.0
        base.forward()
        probes[name] = torch.as_tensor(base.raw_output()["observation"], dtype=torch.float32)
    return probes


def evaluation_episodes(
    env, policy: Policy, *, deterministic: bool, seed: int, gamma: float
) -> EvaluationEpisodes:
    """One episode in each world of `env` (`make.evaluation_env`), its generators
    and torch's seeded `seed` as `trained.evaluate_policy` seeds them: the same
    episodes and scores."""
    env.base_env.set_seed([seed])
    torch.manual_seed(seed)
    td = env.reset()
    start = td.get("observation").clone()
    n = start.shape[0]
    score, discounted = np.zeros(n), np.zeros(n)
    deepest = tip_distance_m(start).double().numpy()
    running = np.ones(n, dtype=bool)
    discount = 1.0
    while running.any():
        td.set("action", policy(td.get("observation"), deterministic))
        td = env.step(td)
        nxt = td.get("next")
        distance = tip_distance_m(nxt.get("observation")).double().numpy()
        deepest[running] = np.minimum(deepest[running], distance[running])
        discounted[running] += discount * nxt.get("reward")[:, 0].double().numpy()[running]
        done = nxt.get("done").reshape(-1).numpy() & running
        score[done] = nxt.get("metric")[:, 0].double().numpy()[done]
        running &= ~done
        discount *= gamma
        td = step_mdp(td)
    return EvaluationEpisodes(start, score, discounted, deepest)


def critic(agents: SACAgents, observation: Tensor, action: Tensor) -> dict[str, np.ndarray]:
    """Q1(s, a), Q2(s, a) and V(s) of a one-agent `agents` at [n, obs], [n, A]."""
    obs, sa = observation.unsqueeze(0), torch.cat([observation, action], -1).unsqueeze(0)
    with torch.no_grad():
        return {
            "q1": agents.q1(sa)[0, :, 0].double().numpy(),
            "q2": agents.q2(sa)[0, :, 0].double().numpy(),
            "v": agents.value(obs)[0, :, 0].double().numpy(),
        }


def mean_action(agents: SACAgents, observation: Tensor) -> Tensor:
    """tanh(mu(s)) [n, A] of a one-agent `agents`."""
    with torch.no_grad():
        return agents.act(observation.unsqueeze(0), deterministic=True)[0]


def entropy_estimate(agents: SACAgents, observation: Tensor) -> float:
    """-mean log pi(a~|s), one draw a~ at each state (noise seeded ENTROPY_SEED)."""
    generator = torch.Generator().manual_seed(ENTROPY_SEED)
    with torch.no_grad():
        mu, log_std = agents.policy_params(observation.unsqueeze(0))
        noise = torch.randn(mu.shape, generator=generator)
        return float(-squashed_sample(mu, log_std, noise)[1].mean())


def _mean(values: np.ndarray, mask: np.ndarray) -> float:
    return float(values[mask].mean()) if mask.any() else float("nan")


def _median(values: np.ndarray, mask: np.ndarray) -> float:
    return float(np.median(values[mask])) if mask.any() else float("nan")


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's r of a and b; NaN when either is constant."""
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


class CheckpointMeasure:
    """Measures a run's checkpoints (`measure`), one after another (`action_change`,
    `lost` and `gained` are against the one measured before).

    Args:
        run_dir: the seed's run directory (its config.yaml).
        episodes: evaluation episodes per checkpoint (their start states are the probes).
        eval_seed: the evaluation env's and the sampled policy's seed.
    """

    def __init__(self, run_dir: Path, episodes: int, eval_seed: int) -> None:
        config = run_dir / "config.yaml"
        if not config.exists():
            raise MissingInputError(f"{run_dir} has no config.yaml: not a seed's run directory")
        self.cfg = yaml.safe_load(config.read_text())
        cell = (self.cfg["algorithm"], self.cfg["task"])
        if cell != ("sac", "peg_insertion"):
            raise InputError(f"{run_dir} is {cell[0]} on {cell[1]}, not sac on peg_insertion")
        if self.cfg["num_envs"] != 1:
            raise InputError(
                "the buffer's episodes are read in storage order, which is the order of "
                f"one world's steps only: this needs num_envs=1, not {self.cfg['num_envs']}"
            )
        if not 1 <= episodes <= MAX_WORLDS:
            raise InputError(f"episodes must be in [1, {MAX_WORLDS}], got {episodes}")
        self.run_dir, self.eval_seed = run_dir, eval_seed
        self.run = load_run(run_dir)
        self.env = evaluation_env(self.cfg, "sac", episodes, eval_seed)
        self.agents = single_agent("sac", self.env, self.cfg)
        self.policy = Policy("sac", self.agents, self.env)  # the agents' parameters, live
        self.probes = probe_states(self.env, PROBE_HEIGHTS_M)
        self._previous: tuple[Tensor, np.ndarray] | None = None  # mean action, successes

    def rolling_at(self, frames: int) -> float:
        """The run's rolling score over its window at `frames` steps (NaN before a full one)."""
        steps, rolling = self.run.rolling()
        done = np.flatnonzero(steps <= frames)
        return float(rolling[done[-1]]) if done.size else float("nan")

    def measure(self, path: Path) -> CheckpointRow:
        """The row of checkpoint `path`."""
        state = load_checkpoint(path)
        agents, gamma = self.agents, self.cfg["gamma"]
        agents.load_state_dict(stack_agents([state["agents"]], agents.state_dict()))
        buffer = buffer_contents(state["buffer"], gamma)
        values = critic(agents, buffer.observation, buffer.action)
        with torch.no_grad():
            next_value = agents.target_value(buffer.next_observation.unsqueeze(0))[0, :, 0]
        target = buffer.reward + gamma * (1.0 - buffer.terminated) * next_value
        td_error = np.abs(values["q1"] - target.double().numpy())
        last = buffer.last
        inserted, finished = buffer.inserted, ~np.isnan(buffer.episode_success)
        quarter = len(buffer.age) // 4
        oldest, newest = np.zeros_like(finished), np.zeros_like(finished)
        oldest[:quarter], newest[len(buffer.age) - quarter :] = True, True
        success, failure = buffer.episode_success == 1.0, buffer.episode_success == 0.0
        age = buffer.age.astype(np.float64)

        probes = {}
        for name, observation in self.probes.items():
            probe = critic(agents, observation, mean_action(agents, observation))
            probes[name] = (float(probe["v"].mean()), probe["q1"])
        runs = {
            deterministic: evaluation_episodes(
                self.env, self.policy, deterministic=deterministic, seed=self.eval_seed,
                gamma=gamma,
            )
            for deterministic in (True, False)
        }  # fmt: skip
        solved = runs[True].score > 0.5
        start_action = mean_action(agents, self.probes["start"])
        change, lost, gained = float("nan"), float("nan"), float("nan")
        if self._previous is not None:
            previous_action, previous_solved = self._previous
            change = float((start_action - previous_action).pow(2).mean().sqrt())
            lost = float((previous_solved & ~solved).sum())
            gained = float((~previous_solved & solved).sum())
        self._previous = start_action, solved
        q1_start = probes["start"][1]
        return CheckpointRow(
            frames=int(state["frames"]),
            rolling=self.rolling_at(int(state["frames"])),
            deterministic=float(runs[True].score.mean()),
            sampled=float(runs[False].score.mean()),
            lost=lost,
            gained=gained,
            failed_deepest_cm=100 * _median(runs[True].deepest_m, ~solved),
            action_change=change,
            alpha=float(agents.log_alpha.detach().exp()[0]),
            entropy=entropy_estimate(agents, buffer.observation),
            success=_mean(buffer.episode_success, finished),
            success_oldest=_mean(buffer.episode_success, finished & oldest),
            success_newest=_mean(buffer.episode_success, finished & newest),
            inserted=float(inserted.mean()),
            failed_end_cm=100 * _median(buffer.episode_end_m, failure),
            age_oldest=float(age.max()),
            age_success=_median(age, success),
            age_failure=_median(age, failure),
            q1_inserted=_mean(values["q1"], inserted),
            q1_not=_mean(values["q1"], ~inserted),
            q2_inserted=_mean(values["q2"], inserted),
            q2_not=_mean(values["q2"], ~inserted),
            v_inserted=_mean(values["v"], inserted),
            v_not=_mean(values["v"], ~inserted),
            g_inserted=_mean(buffer.discounted_return, inserted & finished),
            g_not=_mean(buffer.discounted_return, ~inserted & finished),
            td_last=_mean(td_error, last),
            td_other=_mean(td_error, ~last),
            v_start=probes["start"][0],
            v_halfway=probes["halfway"][0],
            v_probe_inserted=probes["inserted"][0],
            q1_start=float(q1_start.mean()),
            q1_halfway=float(probes["halfway"][1].mean()),
            q1_probe_inserted=float(probes["inserted"][1].mean()),
            g_start=float(runs[True].discounted_return.mean()),
            q1_g_corr=_correlation(q1_start, runs[True].discounted_return),
            q1_gap=_mean(q1_start, solved) - _mean(q1_start, ~solved),
            g_gap=_mean(runs[True].discounted_return, solved)
            - _mean(runs[True].discounted_return, ~solved),
        )

    def close(self) -> None:
        self.env.close()


def checkpoint_paths(archive_dir: Path) -> list[Path]:
    """The `ckpt_<frames>.pt` of `archive_dir`, by frame count."""
    paths = sorted(archive_dir.glob("ckpt_*.pt"), key=lambda p: int(p.stem.removeprefix("ckpt_")))
    if not paths:
        raise MissingInputError(f"no ckpt_<frames>.pt in {archive_dir}")
    return paths


def measure_checkpoints(
    run_dir: Path, archive_dir: Path, episodes: int = 50, eval_seed: int = 10_000
) -> list[CheckpointRow]:
    """One row per checkpoint of `archive_dir`, in order of frames."""
    measure = CheckpointMeasure(run_dir, episodes, eval_seed)
    try:
        return [measure.measure(path) for path in checkpoint_paths(archive_dir)]
    finally:
        measure.close()


MARKDOWN_COLUMNS = {
    "frames": "steps",
    "rolling": "rolling",
    "deterministic": "mean action",
    "sampled": "sampled",
    "lost": "lost",
    "gained": "gained",
    "action_change": "action change",
    "alpha": "alpha",
    "entropy": "entropy",
    "success": "buffer success",
    "success_oldest": "oldest 1/4",
    "success_newest": "newest 1/4",
    "q1_inserted": "Q1 inserted",
    "q1_not": "Q1 not",
    "v_start": "V start",
    "v_probe_inserted": "V inserted",
    "g_start": "G start",
    "q1_g_corr": "r(Q1, G)",
    "q1_gap": "Q1 gap",
    "g_gap": "G gap",
    "td_last": "TD last",
    "td_other": "TD other",
}


def _cell(name: str, value: float) -> str:
    if name == "frames":
        return f"{value:,}"
    if name in ("lost", "gained") and not np.isnan(value):
        return f"{value:.0f}"
    if np.isnan(value):
        return ""
    if name == "alpha":
        return f"{value:.2e}"
    return f"{value:.2f}"


def write_table(rows: list[CheckpointRow], out: Path) -> list[Path]:
    """sac_checkpoints.csv (every column) and sac_checkpoints.md (MARKDOWN_COLUMNS)."""
    out.mkdir(parents=True, exist_ok=True)
    names = [f.name for f in fields(CheckpointRow)]
    csv_path, md_path = out / "sac_checkpoints.csv", out / "sac_checkpoints.md"
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows([asdict(row)[name] for name in names] for row in rows)
    lines = [
        "| " + " | ".join(MARKDOWN_COLUMNS.values()) + " |",
        "|" + "---|" * len(MARKDOWN_COLUMNS),
    ]
    for row in rows:
        values = asdict(row)
        lines.append("| " + " | ".join(_cell(n, values[n]) for n in MARKDOWN_COLUMNS) + " |")
    md_path.write_text("\n".join(lines) + "\n")
    return [csv_path, md_path]


PANELS = {  # panel: its columns (label), on the rolling score's axes when in [0, 1]
    "success rate": {
        "deterministic": "mean action, evaluation episodes",
        "sampled": "sampled, evaluation episodes",
    },
    "buffer: from successful episodes": {
        "success": "all",
        "success_oldest": "oldest quarter",
        "success_newest": "newest quarter",
    },
    "alpha": {"alpha": "alpha"},
    "entropy (nats)": {"entropy": "-mean log pi at buffer states"},
    "values": {
        "q1_inserted": "Q1, buffer, inserted states",
        "q1_not": "Q1, buffer, not inserted",
        "v_probe_inserted": "V, tip 5 mm above the bottom",
        "v_start": "V, start states",
        "g_start": "G of the mean action from the start states",
    },
    "return units": {
        "g_gap": "G gap: solved - failed start states",
        "q1_gap": "Q1 gap: solved - failed start states",
        "td_last": "|TD error| of Q1, episodes' last steps",
        "td_other": "|TD error| of Q1, other steps",
    },
}
SHARED_AXES = ("success rate", "buffer: from successful episodes")


def plot(rows: list[CheckpointRow], run_dir: Path, out: Path) -> list[Path]:
    """sac_checkpoints.png: one panel per PANELS entry against environment steps,
    each with the run's rolling score (every episode's, black; on the panel's own axes
    for the rates, on a right-hand axis otherwise); checkpoints with at most one update
    (frames <= learning_starts) left out."""
    from torchrl_actionspaces.analysis.curves import plt, save_figure

    out.mkdir(parents=True, exist_ok=True)
    run = load_run(run_dir)
    learning_starts = yaml.safe_load((run_dir / "config.yaml").read_text())["learning_starts"]
    rows = [row for row in rows if row.frames > learning_starts]
    steps, rolling = run.rolling()
    x = np.array([row.frames for row in rows]) / 1e6
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(8.5, 2.5 * len(PANELS)), sharex=True)
    for ax, (title, lines) in zip(axes, PANELS.items(), strict=True):
        score_ax = ax if title in SHARED_AXES else ax.twinx()
        score_ax.plot(steps / 1e6, rolling, color="k", lw=0.8, label="rolling score (100)")
        score_ax.axhline(0.8, color="k", ls="--", lw=0.6)
        score_ax.set_ylim(0, 1.05)
        if score_ax is not ax:
            score_ax.set_ylabel("rolling score")
        for name, label in lines.items():
            ax.plot(x, [getattr(row, name) for row in rows], marker="o", ms=3, label=label)
        if title == "alpha":
            ax.set_yscale("log")
        ax.set_ylabel(title, fontsize=8)
        ax.grid(alpha=0.3)
        handles = [
            h for a in dict.fromkeys([ax, score_ax]) for h in a.get_legend_handles_labels()[0]
        ]
        score_ax.legend(
            handles=handles, fontsize=7, ncol=3, loc="lower left", bbox_to_anchor=(0, 1),
            frameon=False,
        )  # fmt: skip
    axes[-1].set_xlabel("environment steps (millions)")
    fig.tight_layout()
    return save_figure(fig, [out / "sac_checkpoints.png"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.sac_checkpoints",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("run_dir", type=Path, help="the seed's run directory")
    parser.add_argument("archive_dir", type=Path, help="its checkpoints ckpt_<frames>.pt")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = measure_checkpoints(args.run_dir, args.archive_dir, args.episodes, args.eval_seed)
    for path in [*write_table(rows, args.out), *plot(rows, args.run_dir, args.out)]:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_cli(main)
