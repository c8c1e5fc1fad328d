"""Steps to criterion (`measure.steps_to_criterion`) on synthetic score sequences."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_actionspaces.records.measure import EpisodeTracker, steps_to_criterion


def test_reached_at_the_first_full_window_above_criterion():
    """Scores 0 for 50 episodes, then 1: the mean of the last 10 first reaches 0.8 at
    episode 58 (8 ones in the window), ending at step 20 * 58."""
    scores = [0.0] * 50 + [1.0] * 50
    steps = [20 * (i + 1) for i in range(100)]
    assert steps_to_criterion(steps, scores, window=10, criterion=0.8) == 20 * 58


def test_never_reached_and_window_not_full():
    assert steps_to_criterion(range(100), [0.79] * 100, window=10) is None
    assert steps_to_criterion(range(9), [1.0] * 9, window=10) is None


def test_reached_then_lost_reports_the_first_reach():
    scores = [1.0] * 10 + [0.0] * 30
    assert steps_to_criterion(np.arange(40) * 7, scores, window=10) == 9 * 7


def test_tracker_orders_episode_ends_across_envs_and_time():
    """Envs step together: element (env i, time t) ends at steps_before + (t + 1) N."""
    done = torch.zeros(2, 5, 1, dtype=torch.bool)
    done[1, 1] = done[0, 3] = done[1, 4] = True
    metric = torch.arange(10, dtype=torch.float32).view(2, 5, 1)
    batch = TensorDict({"next": {"done": done, "metric": metric}}, batch_size=[2, 5])
    tracker = EpisodeTracker(window=2, criterion=5.0)
    finished = tracker.update(batch, steps_before=100)
    assert [(s, m) for s, m, _ in finished] == [(104, 6.0), (108, 3.0), (110, 9.0)]
    assert tracker.rolling == pytest.approx(6.0)
    assert tracker.steps_to_criterion == 110
    clone = EpisodeTracker()
    clone.load_state_dict(tracker.state_dict())
    assert clone.rolling == tracker.rolling and clone.steps_to_criterion == 110


def _episode_batch(scores: list[float]) -> TensorDict:
    """One env whose every step ends an episode with the given scores."""
    n = len(scores)
    return TensorDict(
        {
            "next": {
                "done": torch.ones(n, 1, dtype=torch.bool),
                "metric": torch.tensor(scores).reshape(n, 1),
            }
        },
        batch_size=[n],
    )


def test_tracker_also_windows_match_the_offline_measurement_and_survive_a_reload():
    """A tracker with also_windows=(50,) fed a rising score sequence in batches of 7
    gives, per window, what `steps_to_criterion` computes on the whole sequence; the
    longer window reaches later, `reached_all` only once both have; a tracker reloaded
    from its state_dict midway continues to the same answers."""
    rng = np.random.default_rng(0)
    scores = np.clip(np.linspace(0.0, 1.2, 400) + rng.normal(0, 0.2, 400), 0, 1).tolist()
    steps = np.arange(1, 401)
    expected = {w: steps_to_criterion(steps, scores, window=w) for w in (10, 50)}
    assert expected[10] < expected[50]
    tracker = EpisodeTracker(10, 0.8, also_windows=(50,))
    for start in range(0, 400, 7):
        if start == 203 - 203 % 7:
            state = tracker.state_dict()
            tracker = EpisodeTracker(10, 0.8, also_windows=(50,))
            tracker.load_state_dict(state)
        tracker.update(_episode_batch(scores[start : start + 7]), start)
        done = tracker.end_steps[-1]
        assert tracker.reached_all == (done >= expected[50])
    assert tracker.steps_by_window() == {"10": expected[10], "50": expected[50]}
