"""Keyword options shared by every env: unknown options and ids are clear errors."""
from __future__ import annotations

import gymnasium as gym
import pytest

import slip_envs

IDS = sorted(slip_envs.ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_option_is_a_value_error_listing_the_allowed_ones(env_id):
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['roughnes'\]; allowed: .*roughness"):
        gym.make(env_id, roughnes=0.01)


@pytest.mark.parametrize("env_id", IDS)
def test_params_with_an_unknown_field_is_a_value_error(env_id):
    with pytest.raises(ValueError, match="allowed fields"):
        gym.make(env_id, params={"no_such_field": 1.0})


def test_unknown_env_id_is_gymnasiums_clear_error():
    with pytest.raises(gym.error.Error, match="SLIPX"):
        gym.make("slip_envs/SLIPX-v0")
