"""slip_envs.agents.evaluate: determinism, episode bookkeeping, the closed-loop gait and multipliers,
convergence strides, the report entry, genericity over env ids.

Independent checks: the closed-loop fixed point of FixedAngle is the open-loop gait
found by brentq here; its convergence strides follow from linear theory
(|δy_n| = |λ|ⁿ |δy_0| near the gait); Hopper's deadbeat PD has both multipliers at 0
(notes §2.2.3, tr M = det M = 0).
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

import slip_envs  # noqa: F401
from slip_envs.agents import evaluate as E
from slip_envs.agents.baselines import FixedAngle, baselines_for
from slip_envs.analysis.fixed_points import project_to_energy
from slip_envs.models import SLIP

SLIP_ID = "slip_envs/SLIP-v0"
HOPPER_ID = "slip_envs/Hopper-v0"
DEG = math.pi / 180.0  # one degree [rad]
REPORT_KEYS = {"timesteps", "mean_return", "std_return", "survival_rate", "mean_strides",
               "mean_return_rough", "survival_rate_rough", "mean_strides_rough", "failures",
               "fixed_point", "multipliers", "spectral_radius", "convergence_strides"}


def _beta_star(y: float = 1.0, vx: float = 5.0) -> float:
    m = SLIP()
    x = np.array([y, vx])
    return brentq(lambda b: m.stride(x, np.array([b])).state[0] - y, 60 * DEG, 72 * DEG,
                  xtol=1e-15)


@pytest.fixture(scope="module")
def slip_baselines():
    return baselines_for(SLIP_ID, gym.make(SLIP_ID))


def test_evaluation_is_deterministic_under_a_seed(slip_baselines):
    pol = slip_baselines["lqr"]
    a = E.evaluate_policy(pol, SLIP_ID, n_episodes=3, seed=7).to_report()
    b = E.evaluate_policy(pol, SLIP_ID, n_episodes=3, seed=7).to_report()
    assert a == b
    st1 = E.run_episodes(pol, SLIP_ID, [7, 8, 9], {"roughness": 0.05})
    st2 = E.run_episodes(pol, SLIP_ID, [7, 8, 9], {"roughness": 0.05})
    assert np.array_equal(st1.returns, st2.returns)
    st3 = E.run_episodes(pol, SLIP_ID, [70, 80, 90], {"roughness": 0.05})
    assert not np.array_equal(st1.returns, st3.returns)  # the seeds do matter


def test_episode_bookkeeping(slip_baselines):
    """β = 89° has no flight phase after stance: every episode fails at its first stride."""
    st = E.run_episodes(FixedAngle(89 * DEG), SLIP_ID, [0, 1])
    assert st.survival_rate == 0.0 and st.mean_strides == 0.0 and st.mean_return == 0.0
    assert sum(st.failures.values()) == 2
    # the target-gait angle survives nominal resets near the target for whole episodes
    ok = E.run_episodes(slip_baselines["deadbeat"], SLIP_ID, [0, 1])
    assert ok.survival_rate == 1.0 and ok.strides.tolist() == [200, 200]


def test_fixed_angle_gait_and_multiplier():
    beta = _beta_star()
    ev = E.evaluate_policy(FixedAngle(beta), SLIP_ID, n_episodes=2)
    fp = ev.fixed_point
    assert fp.converged
    np.testing.assert_allclose(fp.state, [1.0, 5.0], atol=1e-8)
    assert fp.action[0] == pytest.approx(beta, abs=1e-12)
    # one trivial multiplier (energy) at 1, reported apart; one nontrivial inside the circle
    assert ev.trivial.sum() == 1
    assert abs(ev.all_multipliers[ev.trivial][0] - 1.0) < 1e-7
    assert ev.multipliers.size == 1 and ev.spectral_radius == pytest.approx(abs(ev.multipliers[0]))
    assert 0.0 < ev.spectral_radius < 1.0


def test_convergence_strides_follow_linear_theory():
    beta = _beta_star()
    pol = FixedAngle(beta)
    model = SLIP()
    xs = np.array([1.0, 5.0])
    lam = float(abs(E.closed_loop_multipliers(pol, model, xs)[1].nontrivial[0]))
    dy = 0.02  # [m], small enough for the linear regime
    x0 = project_to_energy(model, xs + [dy, 0.0], model.energy(xs), 1)
    tol = 1e-3
    # y decides (vx's own threshold is 5x looser and its deviation ~2x larger)
    n_lin = math.ceil(math.log(tol * 1.0 / dy) / math.log(lam))
    n = E.convergence_strides(pol, model, xs, x0, tol=tol)
    assert n is not None and abs(n - n_lin) <= 1
    assert E.convergence_strides(pol, model, xs, xs) == 0
    # a loop that fails has no convergence
    assert E.convergence_strides(FixedAngle(89 * DEG), model, xs, x0) is None


def test_report_entry_schema(slip_baselines):
    ev = E.evaluate_policy(slip_baselines["fixed_angle"], SLIP_ID, n_episodes=2, kind="baseline")
    r = ev.to_report()
    assert set(r) == REPORT_KEYS
    assert ev.kind == "baseline" and r["timesteps"] is None
    assert set(r["fixed_point"]) == {"state", "action", "converged"}
    assert all(isinstance(v, float) for v in r["fixed_point"]["state"])
    assert all(len(z) == 2 for z in r["multipliers"])
    assert isinstance(r["convergence_strides"], int)
    assert 0.0 <= r["survival_rate_rough"] <= 1.0


def test_generic_over_env_ids_hopper_deadbeat():
    env = gym.make(HOPPER_ID)
    pol = baselines_for(HOPPER_ID, env)["deadbeat_pd"]
    ev = E.evaluate_policy(pol, HOPPER_ID, n_episodes=2)
    assert ev.fixed_point.converged
    np.testing.assert_allclose(ev.fixed_point.state, 0.0, atol=1e-9)
    assert ev.trivial.sum() == 0 and ev.multipliers.size == 2
    assert ev.spectral_radius < 1e-4  # a double 0 (nilpotent): eigenvalues ~ sqrt(round-off)
    assert ev.nominal.survival_rate == 1.0


def test_rough_terrain_keywords_cover_the_registered_envs():
    assert set(E.ROUGH_TERRAIN) == set(slip_envs.ENV_IDS)
    env = gym.make(SLIP_ID, **E.ROUGH_TERRAIN[SLIP_ID])
    assert env.unwrapped.roughness > 0


def test_bad_episode_count_and_levels():
    with pytest.raises(ValueError, match="n_episodes"):
        E.evaluate_policy(FixedAngle(1.1), SLIP_ID, n_episodes=0)
    with pytest.raises(ValueError, match="contain 0 and 1"):
        E.evaluate_policy(FixedAngle(1.1), SLIP_ID, n_episodes=1, multiples=(0.0, 2.0))


class _Recorder(gym.Wrapper):
    """Records every episode's reset observation and the ground of every stride."""

    log: list = []

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        _Recorder.log.append({"reset": obs.tolist(), "ground": []})
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        _Recorder.log[-1]["ground"].append(out[4]["ground"])
        return out


def test_paired_episodes_are_shared_across_policies_and_levels(monkeypatch, slip_baselines):
    """Two different policies see the same reset states and the same ground heights at
    every level, and a level only scales the ground draws (common random numbers)."""
    real = gym.make
    monkeypatch.setattr(E.gym, "make", lambda *a, **k: _Recorder(real(*a, **k)))
    logs = {}
    for name in ("lqr", "fixed_angle"):
        _Recorder.log = []
        E.robustness_curve(slip_baselines[name], SLIP_ID, [3, 4, 5], (0.0, 0.5, 1.0))
        logs[name] = _Recorder.log
    a, b = logs["lqr"], logs["fixed_angle"]
    assert len(a) == len(b) == 9
    assert max(len(e["ground"]) for e in b[3:]) > 3  # enough strides to compare
    for ea, eb in zip(a, b):
        assert ea["reset"] == eb["reset"]
        # info["ground"] of a failed stride is the last stance's: compare the strides
        # both completed
        n = min(len(ea["ground"]), len(eb["ground"])) - 1
        assert ea["ground"][:n] == eb["ground"][:n]
    one, two = a[3]["ground"], a[6]["ground"]  # the same episode at 0.5x and 1x rough
    n = min(len(one), len(two)) - 1
    assert n >= 3
    np.testing.assert_allclose(np.array(two[:n]), 2.0 * np.array(one[:n]), rtol=1e-12)
    assert all(g == 0.0 for g in a[0]["ground"])  # level 0 is flat
    assert max(abs(g) for g in one) <= 0.025 + 1e-12


def test_curve_levels_are_multiples_of_the_rough_level(slip_baselines):
    ev = E.evaluate_policy(slip_baselines["lqr"], SLIP_ID, n_episodes=2,
                           multiples=(0.0, 0.5, 1.0))
    assert [st.level for st in ev.curve] == pytest.approx([0.0, 0.025, 0.05])
    assert ev.nominal is ev.curve[0] and ev.rough is ev.curve[2]
    assert ev.table("survived").shape == (3, 2)
