"""slip_envs.agents.frontier: the raised-target family, its ends (the named baselines),
the interpolation and the CLI."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import slip_envs  # noqa: F401
from slip_envs.agents import frontier as F
from slip_envs.agents.baselines import slip_baselines, slip_raised
from slip_envs.agents.disturbance import disturbance
from slip_envs.agents.slipper_baselines import baselines as slipper_baselines
from slip_envs.agents.slipper_baselines import raised


def _same_actions(a, b, states):
    np.testing.assert_array_equal(a.action_batch(states), b.action_batch(states))


def test_slip_family_ends_are_the_named_baselines():
    env = gym.make("slip_envs/SLIP-v0")
    named = slip_baselines(env)
    states = np.array([[1.0, 5.0], [1.02, 4.98], [0.97, 5.03]])
    zero = slip_raised(env, 0.0)
    _same_actions(zero["lqr_raised"], named["lqr"], states)
    _same_actions(zero["deadbeat_raised"], named["deadbeat"], states)
    rough = slip_raised(env, disturbance("slip_envs/SLIP-v0").rough)
    for n in ("lqr_raised", "deadbeat_raised"):
        _same_actions(rough[n], named[n], states)


def test_slip_family_aims_at_the_raised_apex_on_the_energy_level():
    """The raised LQR's gait is (y* + h, sqrt(vx*² − 2 g h)): E = ½ m vx² + m g y kept."""
    env = gym.make("slip_envs/SLIP-v0")
    e = env.unwrapped
    h = 0.02
    x_star = slip_raised(env, h)["lqr_raised"].x_star
    y0, vx0 = map(float, e.target)
    np.testing.assert_allclose(x_star, [y0 + h, np.sqrt(vx0 ** 2 - 2 * e.model.params.g * h)],
                               rtol=0, atol=1e-9)


def test_slipper_family_ends_are_the_named_baselines():
    env = gym.make("slip_envs/SLIPPER-v0")
    named = slipper_baselines(env)
    states = np.array([env.unwrapped.nominal_state()]) + np.array([[0.0, 0.0, 0.0, 0.0],
                                                                   [0.01, -0.02, 0.001, 0.01]])
    _same_actions(raised(env, 0.0)["lqr_raised"], named["lqr"], states)
    _same_actions(raised(env, disturbance("slip_envs/SLIPPER-v0").rough)["lqr_raised"],
                  named["lqr_raised"], states)


def _pt(ret, auc, h):
    return F.Point("p", h, None, np.array([ret]), np.array([auc]))


def test_interpolate_family():
    pts = [_pt(100.0, 0.5, 0.0), _pt(80.0, 0.7, 0.01), _pt(50.0, 0.9, 0.02)]
    assert F.interpolate_family(pts, 0.9, 100.0) == pytest.approx(0.6)
    assert F.interpolate_family(pts, 0.65, 100.0) == pytest.approx(0.8)
    assert F.interpolate_family(pts, 1.01, 100.0) is None
    assert F.interpolate_family(pts, 0.4, 100.0) is None


def test_frontier_on_paired_episodes():
    """Raise 0 and raise r reproduce the named lqr and lqr_raised on the same episodes
    exactly; the reference return is the best named baseline's."""
    res = F.frontier("slip_envs/SLIPPER-v0", raise_multiples=(0.0, 1.0), n_episodes=3,
                     progress=False)
    fam, named = res["family"]["lqr_raised"], res["named"]
    assert fam[0]["return_nominal"] == named["lqr"]["return_nominal"]
    assert fam[0]["auc"] == named["lqr"]["auc"]
    assert fam[1]["auc"] == named["lqr_raised"]["auc"]
    assert res["reference_return"]["return_nominal"] == max(
        v["return_nominal"] for v in named.values())
    assert res["raises"] == [0.0, disturbance("slip_envs/SLIPPER-v0").rough]


def test_cli_refuses_bad_input(capsys, tmp_path):
    assert F.main(["--env", "Hopper-v0", "--out", str(tmp_path)]) == 2
    assert "raised family" in capsys.readouterr().err
    assert F.main(["--env", "SLIP-v0", "--episodes", "0", "--out", str(tmp_path)]) == 2
    assert F.main(["--env", "SLIP-v0", "--model", str(tmp_path / "nope"),
                   "--out", str(tmp_path)]) == 2
    with pytest.raises(ValueError, match="no raised family"):
        F.frontier("slip_envs/Hopper-v0")


def test_frontier_figure(tmp_path):
    res = F.frontier("slip_envs/SLIPPER-v0", raise_multiples=(0.0, 0.5), n_episodes=2,
                     progress=False)
    F.plot_frontier(res, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_matched_return_and_target_box_readings():
    """A 'learned' policy that is the named lqr itself sits on the family's raise-0 point:
    the family's AUC at its return is its own AUC, the best design within 95 % of the
    best return is raise 0 (the other raise loses more), and nothing is in the box."""
    env = gym.make("slip_envs/SLIPPER-v0")
    lqr = slipper_baselines(env)["lqr"]
    res = F.frontier("slip_envs/SLIPPER-v0", {"copy": [(0, lqr)]},
                     raise_multiples=(0.0, 1.0), n_episodes=4, progress=False)
    row = res["learned"]["copy"]["seeds"][0]
    assert row["auc"] == res["named"]["lqr"]["auc"]
    assert row["family_auc_at_return"]["lqr_raised"] == pytest.approx(
        res["named"]["lqr"]["auc"]["mean"], abs=1e-12)
    best = res["family_best_auc_within_return_share"]["lqr_raised"]
    assert best["raise"] == 0.0
    assert best["auc"] == res["named"]["lqr"]["auc"]["mean"]
    assert res["family"]["lqr_raised"][1]["return_share"] < F.RETURN_SHARE
    assert res["family_in_target_box"] == {"lqr_raised": []}
