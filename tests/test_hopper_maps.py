"""Closed-form hopper pitch maps (slip_envs.analysis.hopper_maps) against simulation of the model,
Jury's test, eigenvalues and an independent scipy integration."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slip_envs.agents.hopper_baselines import PitchPD, deadbeat_pd, lqr_pd
from slip_envs.analysis import floquet_multipliers, jury_stable, return_map_jacobian
from slip_envs.analysis import hopper_maps as hm
from slip_envs.models.hopper import Hopper, HopperParams


def random_params(rng, **kw) -> HopperParams:
    m, I = rng.uniform(0.5, 5.0), rng.uniform(0.1, 2.0)
    return HopperParams(m=m, I=I, f=m * 9.81 * rng.uniform(1.2, 5.0),
                        contact_time=rng.uniform(0.05, 0.3), **kw)


# ---------------------------------------------------------------------------------
# discrete maps (eqs. 11, 19)
# ---------------------------------------------------------------------------------
def test_discrete_pd_jacobian_of_simulation_equals_eq19():
    """Closed-loop Jacobian of the model's stride (central differences through
    slip_envs.analysis.return_map_jacobian; the stride never builds M) equals eq. 19 to 1e-8."""
    rng = np.random.default_rng(11)
    for _ in range(25):
        p = random_params(rng)
        kp, kd = rng.uniform(-1.0, 3.0), rng.uniform(-1.0, 1.0)
        x = rng.normal(0.0, 0.2, 2)
        J = return_map_jacobian(Hopper(p), x, policy=PitchPD(kp, kd))
        M = hm.discrete_pd_map(kp, kd, hm.setup_from_params(p))
        np.testing.assert_allclose(J, M, rtol=1e-8, atol=1e-8)


def test_discrete_pd_map_equals_scipy_integration():
    """A second, fully independent path: integrate the pitch ODE with the force profile
    (flight, then F = f for α) in scipy; the map is linear, so unit-vector differences
    give its matrix exactly."""
    rng = np.random.default_rng(12)
    for _ in range(3):
        p = random_params(rng)
        kp, kd = rng.uniform(0.0, 2.0), rng.uniform(0.0, 1.0)
        T, a = p.period, p.contact_time

        def P(x):
            dx = kp * x[0] + kd * x[1]
            s1 = solve_ivp(lambda t, q: [q[1], 0.0], (0, T - a), x, method="DOP853",
                           rtol=1e-12, atol=1e-12)
            s2 = solve_ivp(lambda t, q: [q[1], -p.f * dx / p.I], (0, a), s1.y[:, -1],
                           method="DOP853", rtol=1e-12, atol=1e-12)
            return s2.y[:, -1]

        J = np.column_stack([P(np.eye(2)[i]) - P(np.zeros(2)) for i in range(2)])
        np.testing.assert_allclose(J, hm.discrete_pd_map(kp, kd, hm.setup_from_params(p)),
                                   rtol=1e-9, atol=1e-9)


def test_discrete_p_is_never_stable():
    rng = np.random.default_rng(13)
    for _ in range(200):
        p = random_params(rng)
        s = hm.setup_from_params(p)
        kp = rng.uniform(1e-3, 5.0) * rng.choice([-1.0, 1.0])
        M = hm.discrete_p_map(kp, s)
        K = 0.5 * s.f / s.I * kp
        assert np.linalg.det(M) == pytest.approx(1 + s.alpha * K * (2 * s.T - s.alpha), rel=1e-12)
        if kp > 0:
            assert np.linalg.det(M) > 1.0
        else:
            assert np.trace(M) > 2.0
        assert not jury_stable(M)
        assert np.max(np.abs(np.linalg.eigvals(M))) > 1.0
        # and the simulated map is the same matrix
    J = return_map_jacobian(Hopper(p), [0.0, 0.0], policy=PitchPD(kp, 0.0))
    np.testing.assert_allclose(J, M, rtol=1e-8, atol=1e-8)


def test_discrete_pd_stable_somewhere_and_jury_agrees_with_eigenvalues():
    s = hm.source_setup(0.3, 0.4)
    rng = np.random.default_rng(14)
    n_stable = 0
    for _ in range(300):
        M = hm.discrete_pd_map(rng.uniform(-0.5, 3.0), rng.uniform(-0.2, 1.0), s)
        stable = np.max(np.abs(np.linalg.eigvals(M))) < 1.0
        assert jury_stable(M) == stable
        n_stable += stable
    assert 0 < n_stable < 300


# ---------------------------------------------------------------------------------
# continuous maps (eqs. 27-33) and the hybrid map (eq. 37)
# ---------------------------------------------------------------------------------
def test_continuous_closed_forms_agree_with_expm():
    rng = np.random.default_rng(21)
    s = hm.source_setup(0.35, 0.3)
    kp, kd = rng.uniform(-1.0, 3.0, 400), rng.uniform(-1.0, 1.0, 400)
    K, C = hm.gains_to_KC(kp, kd, s.f, s.I)
    away = np.abs(C * C - 2 * K) * s.alpha ** 2 > 1e-3  # the PD form divides by √(C² − 2K)
    Mx, Mc = hm.continuous_pd_map(kp, kd, s), hm.continuous_pd_map_closed(kp, kd, s)
    np.testing.assert_allclose(Mc[away], Mx[away], rtol=1e-10, atol=1e-10)
    near = ~away  # still defined (r ≠ 0) but cancellation-limited
    np.testing.assert_allclose(Mc[near], Mx[near], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(hm.continuous_p_map_closed(kp, s), hm.continuous_p_map(kp, s),
                               rtol=1e-10, atol=1e-10)
    # undefined points are NaN, not garbage
    unit = hm.PitchSetup(f=1.0, I=0.5, alpha=0.1, T=0.3)  # K = kp, C = kd exactly
    assert np.isnan(hm.continuous_pd_map_closed(2.0, 2.0, unit)).all()  # C² = 2K
    assert np.isfinite(hm.continuous_pd_map_closed(2.0, 2.1, unit)).all()
    assert np.isnan(hm.continuous_p_map_closed(0.0, s)).all()
    # continuous P has det M = 1: never asymptotically stable
    np.testing.assert_allclose(np.linalg.det(hm.continuous_p_map(kp, s)), 1.0, rtol=1e-12)


def test_continuous_pd_simulated_map_equals_expm():
    rng = np.random.default_rng(22)
    for _ in range(10):
        kp, kd = rng.uniform(-0.5, 3.0), rng.uniform(-0.5, 1.0)
        p = random_params(rng, pitch_control="continuous", kp=kp, kd=kd)
        J = return_map_jacobian(Hopper(p), rng.normal(0.0, 0.2, 2), [0.0])
        M = hm.continuous_pd_map(kp, kd, hm.setup_from_params(p))
        np.testing.assert_allclose(J, M, rtol=1e-8, atol=1e-8)


def test_hybrid_map_eq37_time_guards_compose_to_expm_form():
    s = hm.source_setup(0.3, 0.4)
    for kp, kd in ((1.0, 0.3), (0.2, -0.1), (2.5, 0.9)):
        np.testing.assert_allclose(hm.continuous_pd_map_hybrid(kp, kd, s),
                                   hm.continuous_pd_map(kp, kd, s), rtol=1e-12, atol=1e-12)


def test_hybrid_map_eq37_state_guard_matches_simulation():
    """Eq. 37 for a state-based guard: the spring hopper's actuated stance from
    (z, ż) until the leg is back at rest length (z = 0). Compare with central
    differences of an event-located scipy integration."""
    w, zeta, g, a_act = 30.0, 0.15, 9.81, 15.0
    A = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    B = np.array([0.0, a_act - g])
    e = np.array([0.0, 1.0, 0.0])  # guard z = 0

    def flow(z0):
        def ev(t, q):
            return q[0]
        ev.terminal, ev.direction = True, 1
        sol = solve_ivp(lambda t, q: A @ q + B, (0, 1.0), z0, method="DOP853", rtol=1e-13,
                        atol=1e-13, events=ev)
        return sol.t_events[0][0], sol.y_events[0][0]

    z0 = np.array([-0.05, 0.0])
    dt, z1 = flow(z0)
    X1, J = hm.hybrid_linear_map(A, B, e, z0, dt)
    np.testing.assert_allclose(X1[1:], z1, atol=1e-10)
    h = 1e-6
    cols = []
    for i in range(2):
        dz = np.zeros(2)
        dz[i] = h
        tp, zp = flow(z0 + dz)
        tm, zm = flow(z0 - dz)
        cols.append(np.concatenate([[tp - tm], zp - zm]) / (2 * h))
    np.testing.assert_allclose(J[:, 1:], np.column_stack(cols), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(J[1, :], 0.0, atol=1e-12)  # z stays on the guard
    with pytest.raises(ValueError, match="tangent"):
        hm.hybrid_linear_map(np.zeros((2, 2)), np.zeros(2), e, z0, 0.1)


# ---------------------------------------------------------------------------------
# deadbeat and LQR
# ---------------------------------------------------------------------------------
def test_deadbeat_pd_multipliers_and_two_strides():
    rng = np.random.default_rng(31)
    for _ in range(10):
        p = random_params(rng)
        pol = deadbeat_pd(p)
        s = hm.setup_from_params(p)
        K = 1 / (2 * s.alpha * s.T)
        assert (pol.kp, pol.kd) == pytest.approx(
            (2 * s.I * K / s.f, 2 * s.I * (2 - s.alpha ** 2 * K) / (2 * s.alpha) / s.f), rel=1e-13)
        assert (pol.kp, pol.kd) == pytest.approx(hm.deadbeat_gains_ab(*hm.pitch_map_ab(p)),
                                                 rel=1e-12)
        M = hm.discrete_pd_map(pol.kp, pol.kd, s)
        assert np.max(np.abs(np.linalg.eigvals(M))) < 1e-6
        # from the model: analysis' multipliers are zero (a Jordan block, so central
        # differences of size h leave ~sqrt(h * eps)-sized eigenvalues: < 1e-6)
        model = Hopper(p)
        lam = floquet_multipliers(return_map_jacobian(model, [0.0, 0.0], policy=pol))
        assert np.max(np.abs(lam)) < 1e-6
        # simulate: the pitch is exactly back at zero after two strides, not after one
        x = rng.normal(0.0, 0.2, 2)
        x1 = model.stride(x, pol(x)).state
        x2 = model.stride(x1, pol(x1)).state
        assert np.max(np.abs(x1)) > 1e-3
        assert np.max(np.abs(x2)) < 1e-12 * max(1.0, np.max(np.abs(x)) / 0.2)


def test_deadbeat_spring_mode_two_strides():
    p = HopperParams(vertical="spring", f=20.0)
    pol = deadbeat_pd(p)
    v = hm.spring_limit_cycle(p).y_dot
    model = Hopper(p)
    x = np.array([0.1, -0.3, v])
    for _ in range(2):
        x = model.stride(x, pol(x)).state
    assert abs(x[0]) < 1e-12 and abs(x[1]) < 1e-11 and x[2] == pytest.approx(v, rel=1e-12)
    lam = floquet_multipliers(return_map_jacobian(model, [0.0, 0.0, v], policy=pol))
    # the pitch pair is 0; the remaining one is the vertical limit cycle's
    assert sorted(np.abs(lam))[:2] == pytest.approx([0.0, 0.0], abs=1e-6)


def test_lqr_matches_riccati_iteration_and_stabilises():
    p = HopperParams.from_period(0.3, 0.4)
    A, B = hm.pitch_map_ab(p)
    Q, R = np.diag([1.0, 0.1]), np.array([[0.5]])
    pol = lqr_pd(p, Q, R)
    # value iteration of the Riccati recursion (independent of solve_discrete_are)
    P = Q.copy()
    for _ in range(5000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    assert (pol.kp, pol.kd) == pytest.approx((-K[0, 0], -K[0, 1]), rel=1e-9)
    J = return_map_jacobian(Hopper(p), [0.0, 0.0], policy=pol)
    assert np.max(np.abs(np.linalg.eigvals(J))) < 1.0 and jury_stable(J)
    with pytest.raises(ValueError):
        lqr_pd(p, R=[[0.0]])
    with pytest.raises(ValueError):
        deadbeat_pd(HopperParams(pitch_control="continuous"))


def test_pitch_map_ab_spring_matches_model_jacobian():
    p = HopperParams(vertical="spring", f=30.0)
    v = hm.spring_limit_cycle(p).y_dot
    A, B = hm.pitch_map_ab(p, v)
    model = Hopper(p)
    J = return_map_jacobian(model, [0.0, 0.0, v], [0.0])
    from slip_envs.analysis import action_jacobian

    Ju = action_jacobian(model, [0.0, 0.0, v], [0.0])
    np.testing.assert_allclose(J[:2, :2], A, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(Ju[:2], B, rtol=1e-8, atol=1e-8)


# ---------------------------------------------------------------------------------
# the stability region
# ---------------------------------------------------------------------------------
def test_stability_region_closed_form_equals_simulated_jacobians():
    T, duty = 0.3, 0.4
    kp, kd = np.linspace(-0.3, 2.5, 5), np.linspace(-0.1, 0.9, 4)
    region = hm.stability_region(T, duty, kp, kd)
    closed = hm.stability_region(T, duty, kp, kd, method="closed")
    base = HopperParams.from_period(T, duty, I=0.5)
    for c in hm.CONTROLS:
        np.testing.assert_allclose(closed.max_abs[c], region.max_abs[c], rtol=1e-8)
        sim = np.empty((kp.size, kd.size))
        for i, a in enumerate(kp):
            for j, b in enumerate(kd):
                b_used = 0.0 if c.endswith("_p") else b
                if c.startswith("discrete"):
                    J = return_map_jacobian(Hopper(base), [0.0, 0.0], policy=PitchPD(a, b_used))
                else:
                    q = HopperParams.from_period(T, duty, I=0.5, pitch_control="continuous",
                                                 kp=a, kd=b_used)
                    J = return_map_jacobian(Hopper(q), [0.0, 0.0], [0.0])
                sim[i, j] = np.max(np.abs(np.linalg.eigvals(J)))
        np.testing.assert_allclose(sim, region.max_abs[c], rtol=1e-6, atol=1e-7)
        clear = np.abs(sim - 1.0) > 1e-6
        assert ((sim < 1.0) == region.stable[c])[clear].all()
    assert not region.stable["discrete_p"].any() and not region.stable["continuous_p"].any()
    assert region.stable["discrete_pd"].any() and region.stable["continuous_pd"].any()


def test_region_depends_on_period_and_duty():
    kp, kd = np.linspace(0.0, 3.0, 41), np.linspace(0.0, 1.0, 41)
    a = hm.stability_region(0.3, 0.4, kp, kd, controls=("discrete_pd",)).stable["discrete_pd"]
    b = hm.stability_region(0.6, 0.4, kp, kd, controls=("discrete_pd",)).stable["discrete_pd"]
    c = hm.stability_region(0.3, 0.2, kp, kd, controls=("discrete_pd",)).stable["discrete_pd"]
    assert a.any() and b.any() and c.any()
    assert (a != b).any() and (a != c).any()


def test_region_bad_values():
    with pytest.raises(ValueError):
        hm.stability_region(0.3, 1.2, [0.0, 1.0], [0.0, 1.0])
    with pytest.raises(ValueError):
        hm.stability_region(-0.3, 0.5, [0.0, 1.0], [0.0, 1.0])
    with pytest.raises(ValueError):
        hm.stability_region(0.3, 0.5, [], [0.0])
    with pytest.raises(ValueError):
        hm.control_map("pid", 1.0, 1.0, hm.source_setup(0.3, 0.5))


def _parser():
    ap = argparse.ArgumentParser(prog="analysis")
    hm.register_cli(ap.add_subparsers(dest="command"))
    return ap


def test_cli_writes_png_npz_json(tmp_path, capsys):
    out = tmp_path / "region"
    args = _parser().parse_args(["hopper-region", "--period", "0.3", "--duty", "0.4",
                                 "--kp-range", "0", "3", "--kd-range", "0", "1", "--n", "21",
                                 "--out", str(out)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "discrete_pd" in text and "continuous_pd" in text and "deadbeat" in text
    data = np.load(out / "hopper_region.npz")
    assert data["max_abs_discrete_pd"].shape == (21, 21)
    assert not data["stable_discrete_p"].any()
    meta = json.loads((out / "hopper_region.json").read_text())
    assert meta["period"] == 0.3 and meta["n_kp"] == 21
    assert (out / "hopper_region.png").stat().st_size > 1000


@pytest.mark.parametrize("argv", [
    ["--duty", "1.5"], ["--duty", "x"], ["--period", "-1"], ["--n", "1"],
    ["--kp-range", "2", "1"], ["--kd-range", "0", "nan"], ["--controls", "pid"],
])
def test_cli_bad_values(argv, tmp_path, capsys):
    ap = _parser()
    with pytest.raises(SystemExit) as exc:
        args = ap.parse_args(["hopper-region", "--out", str(tmp_path), "--n", "3", *argv])
        args.func(args)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


# ---------------------------------------------------------------------------------
# the fast 2x2 exponential and the figures of the notes (quick mode)
# ---------------------------------------------------------------------------------
def test_expm2_equals_scipy_expm():
    import scipy.linalg

    rng = np.random.default_rng(21)
    X = rng.normal(0.0, 3.0, (60, 2, 2))
    X[:20] = np.array([[0.0, 1.0], [-1e-14, 0.0]])  # δ ~ 0: the series branch
    X[20:40] = np.array([[-2.0, 1.0], [-1.0, -2.0]])  # complex δ (a damped rotation)
    got = hm.expm2(X)
    ref = np.array([scipy.linalg.expm(x) for x in X])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-13)
    s = hm.source_setup(0.5, 0.4)
    kp, kd = np.meshgrid(np.linspace(0, 1, 7), np.linspace(0, 1, 7), indexing="ij")
    np.testing.assert_allclose(hm.control_map("continuous_pd", kp, kd, s, method="cayley"),
                               hm.control_map("continuous_pd", kp, kd, s, method="expm"),
                               rtol=1e-12, atol=1e-13)


def test_figure_hopper_regions_quick(tmp_path):
    data = hm.figure_hopper_regions(tmp_path, quick=True)
    assert (tmp_path / "hopper_regions.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "hopper_regions.json").read_text()) == json.loads(
        json.dumps(data))
    assert data["setup"]["m"] == 1.0 and data["setup"]["I"] == 0.5 and data["setup"]["duty"] == 0.4
    assert len(data["periods"]) >= 3
    for row in data["periods"]:
        T, alpha, f = row["T"], row["alpha"], row["f"]
        assert alpha == pytest.approx(0.4 * T) and f == pytest.approx(9.81 / 0.4)
        # notes §2.2.3 deadbeat: K = 1/(2 α T), C = (2 − α² K)/(2α); kp = 2 I K/f
        K = 1 / (2 * alpha * T)
        C = (2 - alpha ** 2 * K) / (2 * alpha)
        db = row["deadbeat_discrete_pd"]
        assert db["notes_closed_form"]["kp"] == pytest.approx(2 * 0.5 * K / f, rel=1e-12)
        assert db["notes_closed_form"]["kd"] == pytest.approx(2 * 0.5 * C / f, rel=1e-12)
        at = db["project_at_closed_form"]
        assert abs(at["trace"]) < 1e-12 and abs(at["det"]) < 1e-12
        assert at["max_abs_M_squared"] < 1e-12
        # P control is never asymptotically stable (discrete: det > 1; continuous: det = 1)
        assert row["controls"]["discrete_p"]["stable_fraction"] == 0.0
        assert row["controls"]["continuous_p"]["stable_fraction"] == 0.0
        assert row["discrete_p_det"]["project_max_abs_difference"] < 1e-12
        assert row["continuous_p_det"]["project_max_abs_det_minus_1"] < 1e-12
        # the stable fractions recounted independently on the same 41 x 41 grid: the
        # notes' expanded closed forms (eqs. 19, 33) and numpy eigenvalues
        gains = np.linspace(0.0, 1.0, 41)
        s = hm.source_setup(T, 0.4)
        KP, KD = np.meshgrid(gains, gains, indexing="ij")
        for control, M in (("discrete_pd", hm.discrete_pd_map(KP, KD, s)),
                           ("continuous_pd", hm.continuous_pd_map_closed(KP, KD, s))):
            ok = np.isfinite(M).all(axis=(-1, -2))
            lam = np.abs(np.linalg.eigvals(np.where(ok[..., None, None], M, 0.0))).max(axis=-1)
            stable = ok & (lam < 1 - hm.MARGINAL_TOL)
            assert row["controls"][control]["stable_fraction"] == pytest.approx(
                stable.mean(), abs=1.5 / stable.size)  # one border point may round apart


def test_figure_cham_hopper_quick(tmp_path):
    """The numbers behind the Cham figure against closed forms and the independent scipy
    reference: the no-hopping threshold, the damped period, each cycle's period and
    multiplier, and the 100 N cycle the notes' caption denies."""
    import math

    from reference_hopper import reference_spring

    data = hm.figure_cham_hopper(tmp_path, quick=True)
    assert (tmp_path / "cham_hopper.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "cham_hopper.json").read_text()) == json.loads(
        json.dumps(data))
    zeta, w, g = 0.15, 30.0, 9.81
    f_star = g * (1 - math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)))
    assert data["threshold_force"]["closed_form"] == pytest.approx(f_star, rel=1e-14)
    assert data["damped_period"]["project"] == pytest.approx(
        2 * math.pi / (w * math.sqrt(1 - zeta ** 2)), rel=1e-14)
    assert set(data["cases"]) == {"1", "10", "50", "100"}
    low = data["cases"]["1"]["project"]
    assert low["stable_cycle"] is False and low["drop_failure"] == "no_liftoff"
    assert low["rest_compression"] == pytest.approx((1.0 - g) / w ** 2)
    p_of = {f: HopperParams(vertical="spring", f=float(f)) for f in ("10", "50", "100")}
    for f, p in p_of.items():
        pr = data["cases"][f]["project"]
        assert pr["stable_cycle"] is True and 0.0 < pr["multiplier_exact"] < 1.0
        v = pr["y_dot_liftoff"]
        ref = reference_spring(p, (0.0, 0.0, v), 0.0)
        assert ref.failure is None and ref.state[2] == pytest.approx(v, rel=1e-9)  # a cycle
        assert pr["period"] == pytest.approx(ref.t_flight + ref.t_stance, rel=1e-9)
        h = 1e-5 * v
        slope = (reference_spring(p, (0, 0, v + h), 0.0).state[2]
                 - reference_spring(p, (0, 0, v - h), 0.0).state[2]) / (2 * h)
        assert pr["multiplier_exact"] == pytest.approx(slope, abs=1e-6)
    assert data["cases"]["100"]["project"]["period"] == pytest.approx(1.600, abs=5e-4)
    assert data["cases"]["100"]["project"]["multiplier_exact"] == pytest.approx(0.674, abs=5e-4)
    assert data["cases"]["10"]["notes"]["period"] == 0.27
    assert "1.6002 s" in data["finding_100N"] and "0.6737" in data["finding_100N"]
    grf = data["grf"]
    t, F = np.array(grf["t"]), np.array(grf["F"])
    assert t[0] >= 0.0 and np.all(np.diff(t) >= 0) and grf["peak"] == F.max()
    # released from rest 0.3 m up: no force until the touchdown at sqrt(2 h/g)
    assert np.all(F[t < math.sqrt(2 * 0.3 / g) - 1e-9] == 0.0)
