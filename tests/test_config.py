"""Recipe config overrides (torchrl_actionspaces.config)."""

from pathlib import Path

import pytest

from torchrl_actionspaces.config import load_config

PPO_YAML = Path(__file__).resolve().parents[1] / "recipes" / "ppo.yaml"


def test_float_keys_take_exponent_notation_without_a_dot():
    """YAML 1.1 reads "1e-3" as a string; a float key still takes it as 0.001."""
    assert load_config(PPO_YAML, ["lr=1e-3"])["lr"] == 0.001
    assert load_config(PPO_YAML, ["lr=2.5e-4"])["lr"] == 0.00025
    with pytest.raises(ValueError, match="takes a float"):
        load_config(PPO_YAML, ["lr=fast"])
