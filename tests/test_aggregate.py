"""The view across tasks on synthetic runs with answers computed by hand."""

import numpy as np
from test_analysis import STEP, learns_after, write_run

from torchrl_actionspaces.analysis import aggregate
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import make_table

INF = np.inf


def test_improvement_probability_by_hand():
    """[1, 2] against [2, inf]: pairs (1,2) 1, (1,inf) 1, (2,2) 0.5, (2,inf) 1 -> 3.5 / 4.
    Two never-reached runs tie; P(A<B) + P(B<A) = 1 for any samples."""
    assert aggregate.improvement_probability([1, 2], [2, INF]) == 0.875
    assert aggregate.improvement_probability([INF], [INF]) == 0.5
    assert aggregate.improvement_probability([3, 4], [1, 2]) == 0.0
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 4, 5).astype(float), rng.integers(0, 4, 7).astype(float)
    a[0] = b[0] = INF
    total = aggregate.improvement_probability(a, b) + aggregate.improvement_probability(b, a)
    assert abs(total - 1.0) < 1e-12


def synthetic_table(tmp_path):
    """PPO on two tasks, 3 seeds. Hammering: impedance reaches at episodes 10, 11, 12
    (+8 for the window), torque at 30, 31 and never; joint PD ties impedance exactly.
    Pushing: torque at 5, 6, 7, impedance at 20, 21, 22, joint PD never."""
    plan = {
        ("hammer", "impedance"): [10, 11, 12],
        ("hammer", "joint_pd"): [10, 11, 12],
        ("hammer", "torque"): [30, 31, None],
        ("pushing", "impedance"): [20, 21, 22],
        ("pushing", "joint_pd"): [None, None, None],
        ("pushing", "torque"): [5, 6, 7],
    }
    for (task, controller), starts in plan.items():
        for seed, k in enumerate(starts):
            scores = [0.0] * 50 if k is None else learns_after(k)
            write_run(tmp_path, "ppo", task, controller, seed, scores)
    runs, _ = find_runs([tmp_path])
    return make_table(runs, resamples=2000)


def test_ordering_ranks_and_probability_of_improvement(tmp_path):
    table = synthetic_table(tmp_path)
    hammer = aggregate.ordering(table, "ppo", "hammer")
    # impedance and joint PD identical (overlap: ~); torque's median 39 episodes * STEP,
    # its interval [38 * STEP, inf] disjoint from impedance's [18, 20] * STEP: <
    assert hammer == "impedance 0.19 ~ joint PD 0.19 < torque 0.39", hammer
    assert aggregate.ordering(table, "ppo", "pushing") == (
        "torque 0.14 < impedance 0.29 < joint PD *"
    )
    assert aggregate.ranks(table, "ppo", "hammer") == {
        "impedance": 1.5,
        "joint_pd": 1.5,
        "torque": 3.0,
    }
    assert aggregate.ranks(table, "ppo", "pushing") == {
        "torque": 1.0,
        "impedance": 2.0,
        "joint_pd": 3.0,
    }
    # impedance vs torque: hammering every pair faster (1), pushing every pair slower (0)
    point, (low, high) = aggregate.probability_of_improvement(table, "ppo", "impedance", "torque")
    assert point == 0.5 and low == high == 0.5
    # impedance vs joint PD: hammering the same seeds [18, 19, 20] x STEP: 3 pairs faster,
    # 3 ties of 9 -> 0.5; pushing joint PD never reaches -> 1; the mean over tasks 0.75
    point, (low, high) = aggregate.probability_of_improvement(table, "ppo", "impedance", "joint_pd")
    assert point == 0.75
    assert low <= point <= high <= 1.0
    text = aggregate.aggregate_markdown(table)
    assert "| impedance | 1.5 | 2 | 1.75 |" in text
    assert "| joint PD | 1.5 | 3 | 2.25 |" in text


def test_performance_profile_counts_runs_by_tau(tmp_path):
    """Fraction of runs at the criterion by tau: over hammering and pushing, impedance's
    six runs reach at 18, 19, 20, 28, 29, 30 episodes' steps."""
    table = synthetic_table(tmp_path)
    values = [
        v for task in ("hammer", "pushing") for v in table.cells["ppo", task, "impedance"].values
    ]
    grid = np.array([0, 18, 19.5, 30, 10_000]) * STEP
    assert aggregate.profile_curve(values, grid).tolist() == [0, 1 / 6, 2 / 6, 1.0, 1.0]
    never = table.cells["ppo", "pushing", "joint_pd"].values
    assert aggregate.profile_curve(never, grid).tolist() == [0.0] * 5
    paths = aggregate.plot_profiles(table, tmp_path)
    assert all(p.stat().st_size > 1000 for p in paths)
