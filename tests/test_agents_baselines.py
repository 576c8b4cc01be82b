"""slip_envs.agents.baselines: FixedAngle, Deadbeat, LinearFeedback and the baseline registry.

Independent checks: the deadbeat angle is verified with the scipy reference stride
(tests/reference_slip.py), its fallback against a brute-force scan, its Jacobian
against central differences of the policy; the LinearFeedback multipliers against
eig(A + B K) from the open-loop Jacobians and its LQR gain against a Riccati
*iteration* (not scipy's solver); the deadbeat gain against nilpotency.
"""
from __future__ import annotations

import math
import sys
import types

import gymnasium as gym
import numpy as np
import pytest

import slip_envs  # noqa: F401
from slip_envs.agents import baselines as B
from slip_envs.agents.baselines import Deadbeat, FixedAngle, LinearFeedback, baselines_for, slip_gait
from slip_envs.analysis import action_jacobian, find_fixed_point, return_map_jacobian
from slip_envs.analysis.fixed_points import energy_gradient
from reference_slip import reference_apex_stride
from slip_envs.models import SLIP

DEG = math.pi / 180.0  # one degree [rad]
LOW, HIGH = 45 * DEG, 90 * DEG  # SLIP-v0's action box [rad]
TARGET = np.array([1.0, 5.0])  # SLIP-v0's default target apex (y*, vx*) [m, m/s]
MODEL = SLIP()


def test_fixed_angle_is_constant_with_zero_jacobian():
    p = FixedAngle(1.1)
    for x in ([1.0, 5.0], [0.9, 6.0]):
        assert p(np.array(x)).tolist() == [1.1]
        assert np.array_equal(p.jacobian(np.array(x)), np.zeros((1, 2)))
    act, state = p.predict(np.array([[1.0, 5.0], [1.1, 4.0]], dtype=np.float32))
    assert act.shape == (2, 1) and act.dtype == np.float32 and state is None
    with pytest.raises(ValueError, match="beta"):
        FixedAngle(4.0)


@pytest.mark.parametrize("x", [[1.0, 5.0], [1.05, 4.9], [0.95, 5.3], [1.2, 4.4]])
def test_deadbeat_hits_the_target_in_one_stride(x):
    """The next apex height equals the target, by the model and by the scipy reference."""
    x = np.array(x)
    db = Deadbeat(MODEL, 1.0, LOW, HIGH)
    beta = float(db(x)[0])
    assert db.last_status == "root" and LOW <= beta <= HIGH
    assert MODEL.stride(x, np.array([beta])).state[0] == pytest.approx(1.0, abs=1e-10)
    ref = reference_apex_stride(x, beta)
    assert ref is not None
    assert ref[0][0] == pytest.approx(1.0, abs=1e-8)


def test_deadbeat_fallback_minimises_the_miss():
    """Energy below m g y*: no β reaches y* = 1.6 m; the fallback's miss is the smallest
    of a fine brute-force scan over the box."""
    x = np.array([1.0, 3.0])
    target = 1.6
    assert MODEL.energy(x) < MODEL.params.m * MODEL.params.g * target
    db = Deadbeat(MODEL, target, LOW, HIGH)
    beta = float(db(x)[0])
    assert db.last_status == "min_miss" and LOW <= beta <= HIGH
    miss = abs(MODEL.stride(x, np.array([beta])).state[0] - target)
    scan = []
    for b in np.linspace(LOW, HIGH, 2001):
        s = MODEL.stride(x, np.array([b]))
        if s.failure is None:
            scan.append(abs(s.state[0] - target))
    assert miss <= min(scan) + 1e-9


def test_deadbeat_with_no_possible_stride_returns_beta_ref():
    """An apex of 0.5 m is below l0 sin β for every β in [45°, 90°]: no touchdown."""
    db = Deadbeat(MODEL, 1.0, LOW, HIGH, beta_ref=66 * DEG)
    assert float(db(np.array([0.5, 5.0]))[0]) == 66 * DEG
    assert db.last_status == "no_stride"


def test_deadbeat_jacobian_matches_central_differences():
    db = Deadbeat(MODEL, 1.0, LOW, HIGH)
    x = np.array([1.04, 4.9])
    J = db.jacobian(x)
    h = 1e-5
    fd = np.array([(db(x + h * e)[0] - db(x - h * e)[0]) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(J[0], fd, rtol=1e-5, atol=1e-7)


def test_deadbeat_rejects_bad_arguments():
    with pytest.raises(ValueError, match="low < high"):
        Deadbeat(MODEL, 1.0, HIGH, LOW)
    with pytest.raises(ValueError, match="coordinate"):
        Deadbeat(MODEL, 1.0, LOW, HIGH, coordinate="z")


def _gait():
    xs, beta = slip_gait(MODEL, TARGET, LOW, HIGH)
    return xs, np.array([beta])


def test_slip_gait_is_a_fixed_point_of_the_reference():
    xs, u = _gait()
    ref = reference_apex_stride(xs, float(u[0]))
    np.testing.assert_allclose(ref[0], xs, atol=1e-8)


@pytest.mark.parametrize("gain", ["lqr", "deadbeat"])
def test_linear_feedback_multipliers_equal_eig_a_plus_bk(gain):
    xs, u = _gait()
    pol = LinearFeedback.design(MODEL, xs, u, [LOW], [HIGH], gain=gain)
    # open-loop Jacobians, computed here, independently of the policy's own A, B
    A = return_map_jacobian(MODEL, xs, u)
    Bm = action_jacobian(MODEL, xs, u)
    expected = np.sort_complex(np.linalg.eigvals(A + Bm @ pol.K))
    fp = find_fixed_point(MODEL, xs, policy=pol, energy=MODEL.energy(xs))
    assert fp.converged
    np.testing.assert_allclose(fp.state, xs, atol=1e-9)
    np.testing.assert_allclose(np.sort_complex(fp.multipliers), expected, atol=1e-7)
    Jcl = return_map_jacobian(MODEL, fp.state, policy=pol)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Jcl)), expected, atol=1e-7)
    # the energy multiplier stays at 1; the other is the designed one
    assert np.min(np.abs(expected - 1.0)) < 1e-7
    if gain == "deadbeat":
        assert abs(fp.nontrivial[0]) < 1e-7
    else:
        assert 0.0 <= abs(fp.nontrivial[0]) < 1.0


def test_linear_feedback_ignores_the_energy_direction():
    """K ∇E = 0: an energy offset (which no β can correct) produces no action."""
    xs, u = _gait()
    pol = LinearFeedback.design(MODEL, xs, u, [LOW], [HIGH])
    g = energy_gradient(MODEL, xs)
    assert abs(float((pol.K @ g)[0])) < 1e-9 * float(np.linalg.norm(pol.K) * np.linalg.norm(g))


def test_lqr_gain_matches_a_riccati_iteration():
    """K_r from iterating P ← Q + AᵀPA − AᵀPB(R + BᵀPB)⁻¹BᵀPA to convergence."""
    xs, u = _gait()
    pol = LinearFeedback.design(MODEL, xs, u, [LOW], [HIGH])
    T = pol.T
    Ar, Br = T.T @ pol.A @ T, T.T @ pol.B
    Q = np.diag(1.0 / (B.LQR_STATE_FRACTION * np.maximum(np.abs(xs), 1.0)) ** 2)
    Qr = T.T @ Q @ T
    R = np.array([[1.0 / (B.LQR_ACTION_FRACTION * (HIGH - LOW)) ** 2]])
    P = Qr.copy()
    for _ in range(5000):
        G = np.linalg.solve(R + Br.T @ P @ Br, Br.T @ P @ Ar)
        P = Qr + Ar.T @ P @ Ar - Ar.T @ P @ Br @ G
    Kr = -np.linalg.solve(R + Br.T @ P @ Br, Br.T @ P @ Ar)
    np.testing.assert_allclose(pol.K, Kr @ T.T, rtol=1e-8)


def test_ackermann_deadbeat_gain_is_nilpotent():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    Bm = rng.normal(size=(3, 1))
    K = B._deadbeat_gain(A, Bm)
    M = A + Bm @ K
    np.testing.assert_allclose(np.linalg.matrix_power(M, 3), 0.0, atol=1e-8)


def test_linear_feedback_clips_and_zeroes_its_jacobian_there():
    xs, u = _gait()
    pol = LinearFeedback.design(MODEL, xs, u, [LOW], [HIGH])
    far = xs + 50.0 * pol.K[0] / np.linalg.norm(pol.K)  # drives β past the upper bound
    assert float(pol(far)[0]) == HIGH
    assert np.array_equal(pol.jacobian(far), np.zeros((1, 2)))


def test_registry_slip_and_hopper():
    env = gym.make("slip_envs/SLIP-v0")
    b = baselines_for("slip_envs/SLIP-v0", env)
    assert set(b) == {"fixed_angle", "deadbeat", "lqr", "deadbeat_raised", "lqr_raised"}
    hop = gym.make("slip_envs/Hopper-v0")
    hb = baselines_for("slip_envs/Hopper-v0", hop)
    assert hb, "agents/hopper_baselines.py exists, so its baselines must be picked up"
    obs, _ = hop.reset(seed=0)
    for p in hb.values():
        a = p(obs)
        assert a.shape == (1,) and hop.action_space.contains(a.astype(np.float32))
    with pytest.raises(ValueError, match="no baselines known"):
        baselines_for("CartPole-v1", env)


def test_registry_skips_a_missing_module_but_not_a_broken_one(monkeypatch):
    env = gym.make("slip_envs/SLIP-v0")
    monkeypatch.setitem(B.BASELINE_MODULES, "x/Missing-v0", "slip_envs.agents._no_such_baselines")
    assert baselines_for("x/Missing-v0", env) == {}
    # a module that exists but fails on *another* missing import must not be hidden
    broken = types.ModuleType("slip_envs.agents._broken_baselines")

    def _raise(env):  # pragma: no cover - called below
        raise ModuleNotFoundError("No module named 'scipy_nope'", name="scipy_nope")

    broken.baselines = _raise
    monkeypatch.setitem(sys.modules, "slip_envs.agents._broken_baselines", broken)
    monkeypatch.setitem(B.BASELINE_MODULES, "x/Broken-v0", "slip_envs.agents._broken_baselines")
    with pytest.raises(ModuleNotFoundError):
        baselines_for("x/Broken-v0", env)


# --- the robust variants (rules fixed before any learned comparison) -------------------------
ROUGH_SLIP = 0.05  # SLIP-v0's rough roughness [m]
ROUGH_SLIPPER = 0.03  # SLIPPER-v0's rough roughness [m]


def test_raised_slip_baselines_aim_at_the_raised_apex_on_the_same_energy():
    b = baselines_for("slip_envs/SLIP-v0", gym.make("slip_envs/SLIP-v0"))
    g = MODEL.params.g
    vx_r = np.sqrt(TARGET[1] ** 2 - 2.0 * g * ROUGH_SLIP)  # ½vx² + g y conserved
    xr = np.array([TARGET[0] + ROUGH_SLIP, vx_r])
    db = b["deadbeat_raised"]
    assert db.target == pytest.approx(1.05)
    beta = float(db(TARGET)[0])  # from the nominal apex the next apex is the raised one
    ref = reference_apex_stride(TARGET, beta)
    assert ref is not None and ref[0][0] == pytest.approx(1.05, abs=1e-8)
    assert ref[0][1] == pytest.approx(vx_r, abs=1e-7)
    lq = b["lqr_raised"]
    np.testing.assert_allclose(lq.x_star, xr, atol=1e-12)
    ref = reference_apex_stride(xr, float(lq.u_star[0]))  # a periodic gait there
    np.testing.assert_allclose(ref[0], xr, atol=1e-8)


def test_hopper_reward_matched_lqr_is_the_riccati_solution_of_the_reward():
    from slip_envs.analysis.hopper_maps import pitch_map_ab

    env = gym.make("slip_envs/Hopper-v0")
    e = env.unwrapped
    pol = baselines_for("slip_envs/Hopper-v0", env)["lqr_reward_pd"]
    A, Bv = pitch_map_ab(e.model.params)
    Bv = np.asarray(Bv, dtype=float).reshape(2, 1)
    Q = np.diag([1.0 / e.sigma_theta ** 2, 0.0])  # reward 1 - θ²/σ² - c Δx²/dx_max²
    R = np.array([[e.action_cost / e.dx_max ** 2]])
    P = Q.copy()
    for _ in range(20000):
        G = np.linalg.solve(R + Bv.T @ P @ Bv, Bv.T @ P @ A)
        P = Q + A.T @ P @ A - A.T @ P @ Bv @ G
    K = np.linalg.solve(R + Bv.T @ P @ Bv, Bv.T @ P @ A)
    assert [pol.kp, pol.kd] == pytest.approx([-K[0, 0], -K[0, 1]], rel=1e-7)
    M = A + Bv @ np.array([[pol.kp, pol.kd]])
    assert max(abs(np.linalg.eigvals(M))) < 1.0


def test_slipper_raised_lqr_holds_the_raised_gait():
    env = gym.make("slip_envs/SLIPPER-v0")
    e = env.unwrapped
    pol = baselines_for("slip_envs/SLIPPER-v0", env)["lqr_raised"]
    xr = pol.x_star
    assert xr[0] == pytest.approx(e.target[0] + ROUGH_SLIPPER, abs=1e-9)
    assert xr[1] == pytest.approx(e.target[1], abs=1e-9)
    s = e.model.stride(xr, pol.u_star)  # periodic: the stride returns to x*
    np.testing.assert_allclose(s.state, xr, atol=1e-8)


def test_deadbeat_scans_in_one_batch_when_the_model_can():
    """A model with stride_batch (HasStrideBatch) gets the whole scan in one call; the
    angle is the same as the stride-by-stride scan's."""
    from slip_envs.models.base import FAILURES, StrideBatch

    class Batched:
        def __init__(self, m):
            self.m, self.calls = m, 0
            self.params, self.state_names, self.action_names = m.params, m.state_names, m.action_names
            self.conserves_energy = m.conserves_energy

        def stride(self, state, action, **kw):
            return self.m.stride(state, action, **kw)

        def energy(self, state):
            return self.m.energy(state)

        def stride_batch(self, states, actions, grounds=None):
            self.calls += 1
            rows = [self.m.stride(x, u) for x, u in zip(states, actions)]
            code = np.array([0 if r.failure is None else FAILURES.index(r.failure) + 1
                             for r in rows])
            return StrideBatch(np.array([r.state for r in rows]), code,
                               np.array([r.t_stance for r in rows]),
                               np.array([r.t_flight for r in rows]))

    fake = Batched(MODEL)
    x = np.array([1.05, 4.9])
    beta_batch = float(Deadbeat(fake, 1.0, LOW, HIGH)(x)[0])
    assert fake.calls == 1
    assert beta_batch == float(Deadbeat(MODEL, 1.0, LOW, HIGH)(x)[0])
