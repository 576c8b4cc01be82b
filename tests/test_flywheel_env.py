"""slip_envs/FlywheelSLIP-v0: the target gait (periodic by the independent scipy reference,
matched spin, no impact loss), the reward, the starts on the target's energy level, the
energy balance in the absolute frame on rough ground, options, the drawn pose, and the
analytic baselines (their closed-loop multipliers and nominal episodes). The conventions
every env shares are in tests/test_env_conformance.py."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import reference_spoked as ref
import slip_envs  # noqa: F401  (registers the ids)
from slip_envs.envs.flywheel import FlywheelSLIPEnv, matched_gait
from slip_envs.models import FlywheelSLIPParams

ENV_ID = "slip_envs/FlywheelSLIP-v0"
DEG = math.pi / 180.0
#: the default gait as the docstring states it (apex [m, m/s, rad/s], beta [deg], E [J])
DOC_GAIT = (1.0, 5.0, 4.0760)
DOC_BETA_DEG = 66.492
DOC_ENERGY = 1811.4
# natural units of (y, vx, omega) for the default runner (l0 = 1 m, g = 9.81 m/s^2)
UNITS = np.array([1.0, math.sqrt(9.81), math.sqrt(9.81)])


def _rel_err(x, x_ref) -> float:
    return float(np.max(np.abs(x - x_ref) / np.maximum(np.abs(x_ref), UNITS)))


def test_default_target_gait_is_periodic_by_the_scipy_reference():
    env = FlywheelSLIPEnv()
    x, beta = env.nominal_state(), float(env.nominal_action()[0])
    np.testing.assert_allclose(x, DOC_GAIT, atol=5e-5)
    assert beta / DEG == pytest.approx(DOC_BETA_DEG, abs=5e-4)
    assert env.target_energy == pytest.approx(DOC_ENERGY, abs=0.05)
    # matched spin: the rolling rate v_theta / l0 at touchdown, from the closed form
    y, vx, om = x
    vy = -math.sqrt(2 * 9.81 * (y - math.sin(beta)))
    assert om == pytest.approx((vx * math.sin(beta) + vy * math.cos(beta)) / 1.0, rel=1e-12)
    out, nxt, _, _, loss = ref.flywheel_apex_stride(x, beta, ref.Phys())
    assert out is None and _rel_err(nxt, x) < 1e-9
    assert abs(loss) < 1e-9 * env.target_energy


def test_a_target_apex_gives_the_gait_through_it():
    env = FlywheelSLIPEnv(target=(1.05, 5.5))
    x, beta = env.nominal_state(), float(env.nominal_action()[0])
    assert x[:2].tolist() == [1.05, 5.5]
    out, nxt, _, _, _ = ref.flywheel_apex_stride(x, beta, ref.Phys())
    assert out is None and _rel_err(nxt, x) < 1e-9
    with pytest.raises(ValueError, match="no periodic gait"):
        FlywheelSLIPEnv(target=(0.5, 5.0))  # below l0 sin(beta) for every beta of the box
    with pytest.raises(ValueError, match="no periodic gait"):
        matched_gait(env.model, 1.0, 5.0, 80 * DEG, 89 * DEG, 85 * DEG)


def test_reward_on_the_gait_and_off_it():
    env = gym.make(ENV_ID)
    e = env.unwrapped
    env.reset(options={"state": e.nominal_state()})
    obs, r, term, trunc, info = env.step(e.nominal_action())  # float64: the exact beta*
    assert not term and r == pytest.approx(1.0, abs=1e-12)
    assert info["impact_loss"] == pytest.approx(0.0, abs=1e-9)
    # off the gait: the Gaussian of the documented sigmas
    off = e.nominal_state() + [0.02, -0.1, 0.3]
    env.reset(options={"state": off})
    obs, r, term, _, info = env.step(e.nominal_action().astype(np.float32))
    x = e.state
    d = (x - e.nominal_state()) / [0.05, 0.25, 0.25]
    assert not term and r == pytest.approx(math.exp(-0.5 * float(d @ d)), rel=1e-12)
    assert info["impact_loss"] > 0.0  # the spin did not match the new touchdown


def test_random_starts_lie_on_the_target_energy_level_inside_the_noise():
    env = FlywheelSLIPEnv(reset_noise=0.05)
    x0 = env.nominal_state()
    seen = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        s = info["state"]
        assert env.model.energy(s) == pytest.approx(env.target_energy, rel=1e-13)
        assert abs(s[0] / x0[0] - 1) <= 0.05 and abs(s[2] / x0[2] - 1) <= 0.05
        seen.append(s)
    assert np.ptp(np.array(seen), axis=0).min() > 0.0  # every coordinate varies
    # a slow gait: a start 50 % higher has no kinetic energy left on the level
    with pytest.raises(ValueError, match="reset_noise .* too large"):
        FlywheelSLIPEnv(target=(1.0, 3.0), reset_noise=0.5)


def test_absolute_energy_falls_by_the_impact_loss_on_rough_ground():
    """info["energy"] counts heights from the nominal level 0: flight and stance conserve
    it and each touchdown takes exactly its impact loss, whatever the ground heights."""
    env = gym.make(ENV_ID, roughness=0.03)
    e = env.unwrapped
    _, info = env.reset(seed=4)
    energy = e.model.energy(info["state"])
    scale = max(energy, 80 * 9.81)
    grounds, losses = set(), 0.0
    for k in range(40):
        beta = 66.5 * DEG + 0.01 * math.sin(k)
        _, _, term, _, info = env.step(np.array([beta], np.float32))
        if term:
            break
        assert info["energy"] == pytest.approx(energy - info["impact_loss"], abs=1e-9 * scale)
        energy = info["energy"]
        losses += info["impact_loss"]
        grounds.add(info["ground"])
    assert k >= 20 and len(grounds) > 10 and losses > 0.0


@pytest.mark.parametrize("kwargs, match", [
    ({"target": (-1.0, 5.0)}, "target must be a finite apex"),
    ({"target": (1.0, 5.0, 4.0)}, "target must be a finite apex"),
    ({"target": (5.0, 5.0)}, "below 4"),
    ({"sigma_omega": 0.0}, "sigma_omega must be finite, >"),
    ({"beta_range": (1.2, 1.1)}, "beta_range must be"),
    ({"reset_noise": -0.1}, "reset_noise must be finite"),
    ({"params": {"r_g": -0.1}}, "r_g"),
])
def test_bad_options_are_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlywheelSLIPEnv(**kwargs)


def test_params_as_a_dataclass_or_a_dict():
    a = FlywheelSLIPEnv(params=FlywheelSLIPParams(r_g=0.3))
    b = FlywheelSLIPEnv(params={"r_g": 0.3})
    assert a.model.params == b.model.params
    np.testing.assert_array_equal(a.nominal_state(), b.nominal_state())
    # more inertia, another matched spin through the same apex
    assert a.nominal_state()[2] != FlywheelSLIPEnv().nominal_state()[2]


def test_pose_turns_the_body_to_meet_the_leg_at_touchdown():
    env = FlywheelSLIPEnv()
    x, u = env.nominal_state(), env.nominal_action()
    pose = env._pose(x, u)
    beta = float(u[0])
    assert pose.foot == pytest.approx((math.cos(beta), x[0] - math.sin(beta)))
    t_fall = math.sqrt(2 * (x[0] - math.sin(beta)) / 9.81)
    assert pose.body_angle + x[2] * t_fall == pytest.approx(beta, abs=1e-12)
    assert pose.body_radius == 0.2
    s = env.model.stride(x, u, record=True)
    # the recorded body angle at touchdown is the leg's, as the pose assumes
    tr = s.trajectory
    i = int(np.argmin(np.abs(tr.t - tr.events["touchdown"])))
    assert tr["phi"][i] == pytest.approx(beta, abs=1e-9)
    assert tr["phi"][0] == pytest.approx(pose.body_angle, abs=1e-9)


# ---------------------------------------------------------------------------------
# baselines
# ---------------------------------------------------------------------------------
def _episode(env, policy, seed: int) -> tuple[int, bool]:
    obs, info = env.reset(seed=seed)
    x = info["state"]
    for n in range(1, 201):
        _, _, term, trunc, _ = env.step(policy(x).astype(np.float32))
        x = env.unwrapped.state
        if term or trunc:
            return n, term
    return n, False


def test_baselines_multipliers_and_nominal_episodes():
    from slip_envs.agents.baselines import baselines_for
    from slip_envs.agents.evaluate import closed_loop_multipliers

    env = gym.make(ENV_ID)
    e = env.unwrapped
    pols = baselines_for(ENV_ID, env)
    assert set(pols) == {"fixed_angle", "lqr", "deadbeat"}
    xs = e.nominal_state()
    reps = {}
    for name, pol in pols.items():
        np.testing.assert_allclose(pol(xs), e.nominal_action(), atol=1e-9)
        J, rep = closed_loop_multipliers(pol, e.model, xs)
        reps[name] = rep
        # the family multiplier 1 stays (no feedback moves the energy)
        assert np.min(np.abs(rep.multipliers - 1.0)) < 1e-5, name
    # open loop: the rank-2 map's 0 and the stable 0.79 (docstring)
    open_loop = np.sort(reps["fixed_angle"].nontrivial.real)
    assert open_loop == pytest.approx([0.0, 0.7923], abs=2e-4)
    assert reps["lqr"].max_abs < 0.5 * reps["fixed_angle"].max_abs
    assert reps["deadbeat"].max_abs < 0.01  # deadbeat up to the vx/omega split (0.0047)
    for name, pol in pols.items():
        for seed in (0, 1):
            n, term = _episode(env, pol, seed)
            assert not term and n == 200, (name, seed, n)


def test_deadbeat_puts_the_next_apex_at_the_target_height_from_afar():
    """The nonlinear property, not the linearization: from apexes far off the gait the
    next apex height is y* (to the root's tolerance)."""
    from slip_envs.agents.flywheel_baselines import baselines

    env = FlywheelSLIPEnv()
    db = baselines(env)["deadbeat"]
    xs = env.nominal_state()
    for dx in ([0.04, -0.2, 0.3], [-0.03, 0.15, -0.4], [0.0, 0.3, 0.0]):
        x = xs + dx
        s = env.model.stride(x, db(x))
        assert s.failure is None and db.last_status == "root"
        assert s.state[0] == pytest.approx(xs[0], abs=1e-9)
