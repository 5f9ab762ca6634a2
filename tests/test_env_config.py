"""The packaged transport config equals the code's defaults; overrides and bad input."""

from __future__ import annotations

import pytest

from longhot_mjx.env.config import EnvConfig, load_env_config
from longhot_mjx.errors import ConfigError


def test_yaml_matches_defaults():
    assert load_env_config() == EnvConfig()


def test_overrides_and_errors(tmp_path):
    cfg = load_env_config(overrides=["reward.slack=-0.02", "early_termination=true", "oracle_map=occ_obj"])
    assert cfg.reward.slack == -0.02 and cfg.early_termination and cfg.oracle_map == "occ_obj"
    with pytest.raises(ConfigError, match="reward.slak"):
        load_env_config(overrides=["reward.slak=1"])
    with pytest.raises(ConfigError, match="oracle_map"):
        load_env_config(overrides=["oracle_map=full"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_steps: many\n")
    with pytest.raises(ConfigError, match="max_steps"):
        load_env_config(bad)
