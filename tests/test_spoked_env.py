"""slip_envs/SpokedRunner-v0: the target gait (periodic by the independent scipy reference,
the next spoke lands, no impact loss), the reward, the starts on the target's energy
level, the energy balance in the absolute frame on rough ground, the κ box, the batched
energy of the vector env, the drawn pose, and the analytic baselines (closed-loop
multipliers, the two-stride deadbeat by simulation, nominal episodes). The conventions
every env shares are in tests/test_env_conformance.py."""
from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import reference_spoked as ref
import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.envs.spoked import EnvSpokedRunner, SpokedRunnerEnv
from slip_envs.models import SpokedRunner, SpokedRunnerParams

ENV_ID = "slip_envs/SpokedRunner-v0"
#: the default gait as the docstring states it: liftoff [rad, m/s, rad/s], energy [J]
DOC_GAIT = (1.8752, 1.6830, 2.6728)
DOC_ENERGY = 1159.2
UNITS = np.array([1.0, math.sqrt(9.81), math.sqrt(9.81)])  # natural units, l0 = 1 m


def _rel_err(x, x_ref) -> float:
    return float(np.max(np.abs(x - x_ref) / np.maximum(np.abs(x_ref), UNITS)))


def test_default_target_gait_is_periodic_by_the_scipy_reference():
    env = SpokedRunnerEnv()
    x = env.nominal_state()
    np.testing.assert_allclose(x, DOC_GAIT, atol=5e-5)
    assert env.nominal_action().tolist() == [1.0]
    # the energy of a hub rolling at 3 m/s at height l0 with matched spin (closed form)
    assert env.target_energy == pytest.approx(80 * 9.81 + 0.5 * (80 + 3.2) * 9.0, rel=1e-12)
    assert env.target_energy == pytest.approx(DOC_ENERGY, abs=0.05)
    out, nxt, _, _, spoke, loss = ref.spoked_stride(x, 1.0, ref.Phys())
    assert out is None and spoke == 1 and _rel_err(nxt, x) < 1e-9
    assert abs(loss) < 1e-9 * env.target_energy
    # a symmetric gait: the spoke lands at pi - theta*, and the flight turns the rest
    s = env.model.stride(x, env.nominal_action())
    assert s.info["result"].psi_td == pytest.approx(math.pi - x[0], abs=1e-8)


def test_reward_on_the_gait_and_off_it():
    env = gym.make(ENV_ID)
    e = env.unwrapped
    env.reset(options={"state": e.nominal_state()})
    _, r, term, _, info = env.step(e.nominal_action())
    assert not term and r == pytest.approx(1.0, abs=1e-12)
    assert info["spoke"] == 1.0 and info["impact_loss"] == pytest.approx(0.0, abs=1e-9)
    off = e.nominal_state() + [0.03, -0.1, 0.2]
    env.reset(options={"state": off})
    _, r, term, _, info = env.step(np.array([1.2]))
    d = (e.state - e.nominal_state()) / [0.05, 0.25, 0.25]
    assert not term and r == pytest.approx(math.exp(-0.5 * float(d @ d)), rel=1e-12)
    assert info["impact_loss"] > 0.0


def test_random_starts_lie_on_the_target_energy_level_inside_the_noise():
    env = SpokedRunnerEnv()
    x0 = env.nominal_state()
    seen = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        s = info["state"]
        assert env.model.energy(s) == pytest.approx(env.target_energy, rel=1e-13)
        assert abs(s[0] / x0[0] - 1) <= 0.05 and abs(s[2] / x0[2] - 1) <= 0.05
        assert s[1] > 0.0
        seen.append(s)
    assert np.ptp(np.array(seen), axis=0).min() > 0.0
    with pytest.raises(ValueError, match="reset_noise .* too large"):
        SpokedRunnerEnv(reset_noise=0.7)  # theta*(1 + n) beyond pi


def test_absolute_energy_falls_by_the_impact_loss_on_rough_ground():
    env = gym.make(ENV_ID, roughness=0.01)
    e = env.unwrapped
    _, info = env.reset(seed=2)
    energy = e.model.energy(info["state"])
    scale = max(energy, 80 * 9.81)
    rng = np.random.default_rng(0)
    grounds, losses = set(), 0.0
    for k in range(40):
        _, _, term, _, info = env.step(np.array([rng.uniform(0.9, 1.1)]))
        if term:
            break
        assert info["energy"] == pytest.approx(energy - info["impact_loss"], abs=1e-9 * scale)
        energy = info["energy"]
        losses += info["impact_loss"]
        grounds.add(info["ground"])
    assert k >= 20 and len(grounds) > 10 and losses > 0.0


def test_kappa_box_and_bad_options():
    assert SpokedRunnerEnv(kappa_range=(0.1, 10.0)).action_space.high[0] == 10.0
    for bad in ((0.05, 2.0), (0.5, 11.0), (1.2, 2.0), (0.5, 0.9), (2.0, 0.5)):
        with pytest.raises(ValueError, match="kappa_range must be"):
            SpokedRunnerEnv(kappa_range=bad)
    for kwargs, match in (({"target": -3.0}, "target .* must be finite, >"),
                          ({"target": "3"}, "real number"),
                          ({"sigma_theta": 0.0}, "sigma_theta must be finite, >"),
                          ({"params": {"d": 1}}, "d"),
                          ({"target": 0.5}, "no symmetric periodic gait")):
        with pytest.raises(ValueError, match=match):
            SpokedRunnerEnv(**kwargs)
    a = SpokedRunnerEnv(params=SpokedRunnerParams(d=8))
    b = SpokedRunnerEnv(params={"d": 8})
    np.testing.assert_array_equal(a.nominal_state(), b.nominal_state())


def test_batched_strides_report_the_energy_of_the_single_strides_bit_for_bit():
    """EnvSpokedRunner adds ``energy`` to SpokedRunner.stride_batch (which lacks it), so
    the native vector env batches instead of falling back to a loop."""
    model = EnvSpokedRunner()
    x = SpokedRunnerEnv().nominal_state()
    rng = np.random.default_rng(3)
    states = x * (1 + rng.uniform(-0.08, 0.08, (64, 3)))
    kappas = rng.uniform(0.3, 3.0, (64, 1))
    grounds = rng.uniform(-0.02, 0.02, 64)
    b = model.stride_batch(states, kappas, grounds)
    assert "energy" not in SpokedRunner().stride_batch(states, kappas, grounds).info
    failed = 0
    for i in range(64):
        s = model.stride(states[i], kappas[i], ground=float(grounds[i]))
        if s.failure is None:
            assert b.info["energy"][i] == s.info["energy"]  # bit for bit
        else:
            failed += 1
            assert math.isnan(b.info["energy"][i])
    assert 0 < failed < 64
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "falling back to a loop" warning
        _, _, _, _, infos = venv.step(np.ones((3, 1), np.float32))
    assert np.isfinite(infos["energy"]).all()


def test_pose_draws_every_spoke_at_the_spacing():
    env = SpokedRunnerEnv()
    x = env.nominal_state()
    pose = env._pose(x, env.nominal_action())
    assert pose.foot == (0.0, 0.0)
    assert pose.mass == pytest.approx((-math.cos(x[0]), math.sin(x[0])))
    assert pose.body_angle == x[0] and len(pose.spokes) == 5
    np.testing.assert_allclose(np.diff((x[0],) + pose.spokes), -math.pi / 3)


# ---------------------------------------------------------------------------------
# baselines
# ---------------------------------------------------------------------------------
def test_baselines_multipliers_and_nominal_episodes():
    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.evaluate import closed_loop_multipliers

    env = gym.make(ENV_ID)
    e = env.unwrapped
    pols = baselines_for(ENV_ID, env)
    assert set(pols) == {"fixed_kappa", "lqr", "deadbeat"}
    xs = e.nominal_state()
    reps = {}
    for name, pol in pols.items():
        assert pol(xs).tolist() == pytest.approx([1.0], abs=1e-12)
        J, rep = closed_loop_multipliers(pol, e.model, xs)
        reps[name] = rep
        assert np.min(np.abs(rep.multipliers - 1.0)) < 1e-5, name  # the family's 1
    assert reps["fixed_kappa"].max_abs == pytest.approx(0.8785, abs=2e-4)  # docstring
    assert reps["lqr"].max_abs < 0.7 * reps["fixed_kappa"].max_abs
    assert reps["deadbeat"].max_abs < 1e-3
    for name, pol in pols.items():
        for seed in (0, 1, 2):
            obs, info = env.reset(seed=seed)
            x = info["state"]
            for n in range(1, 201):
                _, _, term, trunc, _ = env.step(pol(x))
                x = e.state
                if term or trunc:
                    break
            assert not term and n == 200, (name, seed, n)


def test_deadbeat_settles_in_two_strides_by_simulation():
    """Nilpotent on the level set: after two strides a small deviation on the energy
    level is gone to second order (it shrinks like its square), while the passive runner
    keeps most of it."""
    from slip_envs.agents.spoked_baselines import baselines

    env = SpokedRunnerEnv()
    pols = baselines(env)
    model, xs = env.model, env.nominal_state()
    after = {}
    for eps in (1e-3, 4e-3):
        x0 = model.with_energy(xs + eps * np.array([1.0, 0.0, -1.0]), env.target_energy, 1)
        dev0 = np.abs(x0 - xs).max()
        out = {}
        for name in ("deadbeat", "fixed_kappa"):
            x = x0
            for _ in range(2):
                x = model.stride(x, pols[name](x)).state
            out[name] = np.abs(x - xs).max()
        assert out["fixed_kappa"] > 0.3 * dev0  # the passive runner rings slowly
        assert out["deadbeat"] < 5.0 * dev0 ** 2, (eps, out, dev0)
        after[eps] = out["deadbeat"]
    # four times the deviation, sixteen times the rest: it is second order
    assert 12.0 < after[4e-3] / after[1e-3] < 20.0
