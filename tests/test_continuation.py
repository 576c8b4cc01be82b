"""Pseudo-arclength continuation: closed forms on toy maps, independent locations on SLIP,
published SLIP facts, the source's g~ = 0.46 fold, and the stability map's refinement."""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from slip_envs.analysis.continuation import (IteratedMap, Parameter, Setting, continue_branch,
                                             resolve_parameter)
from slip_envs.analysis.dimensionless import source_si_params
from slip_envs.analysis.fixed_points import find_fixed_point, locate_bifurcation
from slip_envs.analysis.linearize import fd_jacobian, linearize
from slip_envs.analysis.sweeps import SLIPTouchdownSweep, stability_map
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models.base import Stride, failed

sys.path.insert(0, str(Path(__file__).parent))
from reference_slip import reference_apex_stride  # noqa: E402

P_SLIP = SLIPParams()  # Seyfarth's runner: m = 80 kg, k = 20 kN/m, l0 = 1 m
E_SLIP = P_SLIP.m * P_SLIP.g * 1.0 + 0.5 * P_SLIP.m * 5.0**2  # 1 m apex at 5 m/s [J]
FOLD_DEG, FLIP_DEG = 66.3055, 68.8536  # published edges of the stable band at 20 kN/m
BETA_72 = math.radians(72.0)
G_TILDE = 0.46


# --- toy maps with closed forms ---------------------------------------------------------------
@dataclass(frozen=True)
class LogisticParams:
    r: float = 2.8


class Logistic:
    """x' = r x (1 - x): fixed point 1 - 1/r, multiplier 2 - r (flip at r = 3); the
    period-2 orbit ((r+1) +/- sqrt((r-3)(r+1))) / (2r). Fails outside (-1, 2)."""

    state_names = ("x",)
    action_names = ("unused",)
    conserves_energy = False

    def __init__(self, params: LogisticParams = LogisticParams()):
        self.params = params

    def stride(self, state, action, *, ground=0.0, record=False):
        x = float(state[0])
        if not -1.0 < x < 2.0:
            return failed(1, "fell")
        return Stride(np.array([self.params.r * x * (1.0 - x)]), None, 0.1, 0.1)

    def energy(self, state):
        return None


class Saddle:
    """x' = x + mu - x^2 (action mu): fixed points +/- sqrt(mu), multipliers 1 -/+ 2 sqrt(mu);
    a fold at mu = 0."""

    state_names = ("x",)
    action_names = ("mu",)
    conserves_energy = False
    params = None

    def stride(self, state, action, *, ground=0.0, record=False):
        x = float(state[0])
        return Stride(np.array([x + float(action[0]) - x * x]), None, 0.1, 0.1)

    def energy(self, state):
        return None


class DelayedLogistic:
    """(x, y)' = (y, a y (1 - x)): fixed point x = y = 1 - 1/a, complex multipliers with
    |mu|^2 = a - 1, so a Neimark-Sacker bifurcation at a = 2."""

    state_names = ("x", "y")
    action_names = ("a",)
    conserves_energy = False
    params = None

    def stride(self, state, action, *, ground=0.0, record=False):
        x, y = (float(v) for v in state)
        return Stride(np.array([y, float(action[0]) * y * (1.0 - x)]), None, 0.1, 0.1)

    def energy(self, state):
        return None


def test_fold_of_the_saddle_node_normal_form():
    br = continue_branch(Saddle(), [0.5], "mu", action=[0.25], bounds=(-0.5, 0.5), direction=-1,
                         switch=False)
    (fold,) = br.find("fold")
    assert fold.located and abs(fold.value) < 1e-9
    assert fold.point.state[0] == pytest.approx(0.0, abs=1e-4)
    # through the fold onto the other branch, every point on x^2 = mu with 1 - 2x
    for p in br.points:
        assert p.state[0] ** 2 == pytest.approx(p.parameter, abs=1e-9)
        assert p.nontrivial[0].real == pytest.approx(1.0 - 2.0 * p.state[0], abs=1e-6)
        assert p.stable == (0.0 < p.state[0] < 1.0)
    assert br.states[0, 0] > 0 > br.states[-1, 0]
    assert br.stop_reason[0].startswith("reached the bound")


def test_flip_and_period_two_branch_of_the_logistic_map():
    model = Logistic()
    br = continue_branch(model, [1 - 1 / 2.8], "params:r", action=[0.0], bounds=(2.5, 3.5))
    (flip,) = br.find("flip")
    assert flip.located and flip.value == pytest.approx(3.0, abs=1e-9)
    assert flip.eigenvector is not None
    for p in br.points:
        assert p.state[0] == pytest.approx(1 - 1 / p.parameter, abs=1e-10)
        assert p.nontrivial[0].real == pytest.approx(2 - p.parameter, abs=1e-6)
    (two,) = br.children
    assert two.period == 2 and len(two.points) > 5
    for p in two.points:
        r = p.parameter
        assert r > 3.0  # supercritical: the period-2 orbit exists past the flip
        root = math.sqrt((r - 3) * (r + 1))
        expect = sorted([((r + 1) - root) / (2 * r), ((r + 1) + root) / (2 * r)])
        np.testing.assert_allclose(sorted(p.orbit[:, 0]), expect, atol=1e-8)
        # multiplier of P o P: product of r (1 - 2x) over the orbit
        lam = np.prod([r * (1 - 2 * x) for x in p.orbit[:, 0]])
        assert p.nontrivial[0].real == pytest.approx(lam, abs=1e-5)
        assert p.stable == (abs(lam) < 1)
    # the period-2 orbit itself doubles again at r = 1 + sqrt(6) (period 4)
    flips = two.find("flip")
    assert flips and flips[0].value == pytest.approx(1 + math.sqrt(6), abs=1e-7)


def test_neimark_sacker_of_the_delayed_logistic_map():
    br = continue_branch(DelayedLogistic(), [1 - 1 / 1.8] * 2, "a", action=[1.8],
                         bounds=(1.7, 2.3), switch=False)
    (ns,) = br.find("neimark_sacker")
    assert ns.located and ns.value == pytest.approx(2.0, abs=1e-8)
    assert not br.find("fold") and not br.find("flip")


# --- SLIP: the Seyfarth branch -------------------------------------------------------------------
@pytest.fixture(scope="module")
def seyfarth():
    model = SLIP(P_SLIP)
    beta = math.radians(68.0)
    start = find_fixed_point(model, [0.94, 5.1], [beta], energy=E_SLIP)
    assert start.stable
    br = continue_branch(model, start.state, "beta", action=[beta], energy=E_SLIP,
                         bounds=(math.radians(60.0), math.radians(75.0)), direction="both")
    return model, br


def test_seyfarth_fold_and_flip_match_published_and_independent_locations(seyfarth):
    model, br = seyfarth
    (fold,) = br.find("fold")
    (flip,) = br.find("flip")
    assert math.degrees(fold.value) == pytest.approx(FOLD_DEG, abs=1e-4)
    assert math.degrees(flip.value) == pytest.approx(FLIP_DEG, abs=1e-4)
    assert fold.located and flip.located
    assert fold.accuracy < 1e-8 and flip.accuracy < 1e-8
    assert fold.point.nontrivial[0] == pytest.approx(1.0, abs=1e-6)
    assert flip.point.nontrivial[0] == pytest.approx(-1.0, abs=1e-6)
    # independent location: Newton on the augmented system of fixed_points
    for b, kind in ((fold, "fold"), (flip, "flip")):
        ref = locate_bifurcation(model, b.point.state + [2e-3, 0.0], [b.value + 2e-4], kind,
                                 "beta", energy=E_SLIP)
        assert ref.converged
        assert b.value == pytest.approx(ref.value, abs=1e-8)


def test_seyfarth_branch_is_periodic_and_stable_exactly_in_the_band(seyfarth):
    model, br = seyfarth
    fold, flip = br.find("fold")[0].value, br.find("flip")[0].value
    i_fold = br.find("fold")[0].index
    assert br.find("fold")[0].point.state[0] < 1.2
    for k, p in enumerate(br.points):
        assert p.residual < 1e-9
        assert model.energy(p.state) == pytest.approx(E_SLIP, rel=1e-12)
        lower = k > i_fold  # after the fold (in the branch's order) comes the stable side
        in_band = fold < p.parameter < flip
        assert p.stable == (lower and in_band), (k, math.degrees(p.parameter), p.max_abs)
    assert br.stable.any()
    # a few points against the scipy reference stride
    for p in br.points[:: max(1, len(br.points) // 5)]:
        ref = reference_apex_stride(p.state, p.action[0], m=P_SLIP.m, k=P_SLIP.k, l0=P_SLIP.l0,
                                    g=P_SLIP.g)
        np.testing.assert_allclose(ref[0], p.state, rtol=0, atol=1e-8)


def test_period_two_branch_leaves_the_flip(seyfarth):
    model, br = seyfarth
    flip = br.find("flip")[0]
    (two,) = br.children
    assert two.period == 2 and len(two.points) >= 5
    first = two.points[0]
    assert abs(first.parameter - flip.value) < math.radians(0.05)
    split = [abs(p.orbit[0, 0] - p.orbit[1, 0]) for p in two.points]
    assert split[0] < 0.01 and max(split) > 2 * split[0]
    for p in two.points:
        # subcritical here: the period-2 orbit lies on the stable side of the flip
        assert p.parameter < flip.value
        a = model.stride(p.orbit[0], [p.parameter])
        np.testing.assert_allclose(a.state, p.orbit[1], atol=1e-9)
        np.testing.assert_allclose(model.stride(a.state, [p.parameter]).state, p.orbit[0],
                                   atol=1e-8)
        assert not p.stable and p.max_abs > 1.0


def test_closed_loop_gain_moves_the_multiplier_through_minus_one():
    """beta = beta* + K (y - y*) keeps the gait and shifts the multiplier linearly in K:
    lambda(K) = lambda0 + b K with b = d y'/d beta (on the energy level). The flip is at
    K = (-1 - lambda0) / b, b from a central difference of the open-loop map."""
    model = SLIP(P_SLIP)
    beta0 = math.radians(68.0)
    fp = find_fixed_point(model, [0.94, 5.1], [beta0], energy=E_SLIP)
    y0 = fp.state[0]
    lam0 = fp.nontrivial[0].real
    h = 1e-6
    b = (model.stride(fp.state, [beta0 + h]).state[0]
         - model.stride(fp.state, [beta0 - h]).state[0]) / (2 * h)
    k_flip = (-1.0 - lam0) / b

    def build(K):
        return Setting(model, None, lambda x, K=K: np.array([beta0 + K * (x[0] - y0)]), E_SLIP)

    param = Parameter("K", 0.0, build, "rad/m", scale=1.0)
    lo, hi = sorted((0.0, 2.0 * k_flip))
    br = continue_branch(model, fp.state, param, energy=E_SLIP, bounds=(lo, hi),
                         direction=1 if k_flip > 0 else -1, switch=False)
    (flip,) = br.find("flip")
    assert flip.value == pytest.approx(k_flip, abs=1e-5)
    for p in br.points:
        np.testing.assert_allclose(p.state, fp.state, atol=1e-9)
        assert p.nontrivial[0].real == pytest.approx(lam0 + b * p.parameter, abs=1e-5)


def test_energy_as_the_parameter():
    model = SLIP(P_SLIP)
    beta = math.radians(68.0)
    fp = find_fixed_point(model, [0.94, 5.1], [beta], energy=E_SLIP)
    br = continue_branch(model, fp.state, "energy", action=[beta], energy=E_SLIP,
                         bounds=(0.98 * E_SLIP, 1.02 * E_SLIP), switch=False, max_points=30)
    assert len(br.points) > 3
    for p in br.points:
        assert model.energy(p.state) == pytest.approx(p.parameter, rel=1e-12)
        assert np.max(np.abs(model.stride(p.state, [beta]).state - p.state)) < 1e-9


# --- the source's system: g~ = 0.46, beta = 72 deg ------------------------------------------------
def _touchdown(k_tilde: float, g_tilde: float = G_TILDE) -> SLIPTouchdown:
    return SLIPTouchdown(source_si_params(k_tilde, g_tilde), speed=1.0)


def _fold_by_bisection() -> float:
    """The fold in k~ independently: P(delta) - delta is negative between the stable and
    the unstable gait, and its minimum over delta reaches 0 at the fold; found with
    scipy's bounded scalar minimiser and brentq on k~ (no continuation, no Jacobian)."""

    def gap(k):
        m = _touchdown(k)

        def residual(d):
            s = m.stride([d], [BETA_72])
            return 1.0 if s.failure else s.state[0] - d
        return minimize_scalar(residual, bounds=(0.2, 0.4), method="bounded",
                               options={"xatol": 1e-10}).fun

    return brentq(gap, 17.85, 17.95, xtol=1e-10)


def test_source_branch_in_k_tilde_through_the_fold():
    k0 = 17.5
    fp = find_fixed_point(_touchdown(k0), [0.19], [BETA_72])
    assert fp.stable
    br = continue_branch(_touchdown(k0), fp.state, "k", action=[BETA_72], bounds=(15.0, 20.0),
                         switch=False)
    (fold,) = br.find("fold")
    assert fold.located and fold.value == pytest.approx(_fold_by_bisection(), abs=1e-6)
    assert fold.value == pytest.approx(17.908, abs=1e-3)
    before = [p for p in br.points[: fold.index + 1]]
    after = [p for p in br.points[fold.index + 1:]]
    assert all(p.nontrivial[0].real < 1 for p in before)
    assert after and all(p.nontrivial[0].real > 1 and not p.stable for p in after)
    # the gaits a 24-start scan misses at k~ = 17.88 and 17.90 are on the branch
    for k, lam in ((17.88, 0.942), (17.90, 0.969)):
        near = min(before, key=lambda p: abs(p.parameter - k))
        fk = find_fixed_point(_touchdown(k), near.state, [BETA_72])
        assert fk.converged and fk.nontrivial[0].real == pytest.approx(lam, abs=1e-3)


def test_stability_map_refinement_finds_the_near_fold_gaits():
    spec = SLIPTouchdownSweep(g_tilde=G_TILDE)  # default n_scan = 24
    ks = [17.84, 17.86, 17.88, 17.90, 17.92]
    plain = stability_map(spec, ks, [BETA_72], workers=1, progress=False, refine=False)
    refined = stability_map(spec, ks, [BETA_72], workers=1, progress=False)
    assert plain.n_fixed[:, 0].tolist() == [2, 2, 0, 0, 0]  # the scan alone misses them
    assert refined.n_fixed[:, 0].tolist() == [2, 2, 2, 2, 0]
    assert refined.n_stable[:, 0].tolist() == [1, 1, 1, 1, 0]
    lam = sorted(p["lambda_re"] for p in refined.points if p["row"] == 3)
    assert lam[0] == pytest.approx(0.969, abs=1e-3) and lam[1] > 1.0
    for p in refined.points:  # each one periodic under the model itself
        m = _touchdown(p["row_value"])
        assert abs(m.stride(p["state"], p["action"]).state[0] - p["state"][0]) < 1e-9


# --- naming the parameter, P o P, bad input ---------------------------------------------------------
def test_parameter_names_resolve_and_rebuild():
    model = _touchdown(17.5)
    s = Setting(model, [BETA_72])
    assert resolve_parameter(s, "beta").value == BETA_72
    assert resolve_parameter(s, "action:beta").name == "beta"
    kp = resolve_parameter(s, "params:k", start=[0.2])
    rebuilt = kp.build(18.0).model
    # the pickling state keeps the touchdown speed (the constructor's default is 5 m/s)
    assert isinstance(rebuilt, SLIPTouchdown) and rebuilt.speed == 1.0 and rebuilt.params.k == 18.0
    with pytest.raises(ValueError, match="unknown parameter"):
        resolve_parameter(s, "stiffness")
    with pytest.raises(ValueError, match="prefix"):
        resolve_parameter(s, "policy:k")
    with pytest.raises(ValueError, match="energy="):
        resolve_parameter(s, "energy")
    with pytest.raises(ValueError, match="under a policy"):
        resolve_parameter(Setting(model, None, lambda x: [BETA_72]), "beta")


def test_g_tilde_through_a_builder():
    k = 17.5
    param = Parameter("g_tilde", G_TILDE, lambda g: Setting(_touchdown(k, g), [BETA_72]), "1")
    fp = find_fixed_point(_touchdown(k), [0.19], [BETA_72])
    br = continue_branch(_touchdown(k), fp.state, param, action=[BETA_72],
                         bounds=(0.44, 0.48), switch=False, max_points=20)
    for p in br.points[:: 4]:
        q = find_fixed_point(_touchdown(k, p.parameter), p.state, [BETA_72])
        assert q.converged and q.state[0] == pytest.approx(p.state[0], abs=1e-9)


def test_iterated_map_linearization_is_the_chain_rule():
    model = SLIP(P_SLIP)
    x, u = np.array([0.95, 5.1]), np.array([math.radians(68.0)])
    two = IteratedMap(model, 2)
    P, J, Ju = two.linearize(x, u)
    np.testing.assert_allclose(P, model.stride(model.stride(x, u).state, u).state, atol=1e-12)
    Jfd = fd_jacobian(lambda z: two.stride(z, u).state, x)
    np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-6)
    Jufd = fd_jacobian(lambda v: two.stride(x, v).state, u)
    np.testing.assert_allclose(Ju, Jufd, rtol=1e-5, atol=1e-6)
    assert linearize(two, x, u)[0] == pytest.approx(P)


@pytest.mark.parametrize("kwargs, message", [
    ({"bounds": (1.3, 1.2)}, "bounds"),
    ({"bounds": (1.25, 1.3)}, "bounds"),
    ({"step": -1.0}, "step"),
    ({"step": 1.0}, "min_step <= step"),
    ({"max_points": 1}, "max_points"),
    ({"direction": 0}, "direction"),
    ({"start": [np.nan, 5.0]}, "finite"),
    ({"start": [0.9]}, "coordinates"),
])
def test_bad_arguments(kwargs, message):
    model = SLIP(P_SLIP)
    args = {"start": [0.94, 5.1], "action": [math.radians(68.0)], "energy": E_SLIP,
            "bounds": (1.1, 1.3)}
    args.update(kwargs)
    start = args.pop("start")
    with pytest.raises(ValueError, match=message):
        continue_branch(model, start, "beta", **args)


def test_no_fixed_point_near_the_start_is_an_error():
    with pytest.raises(ValueError, match="no fixed point near the start"):
        continue_branch(Saddle(), [0.5], "mu", action=[-1.0], bounds=(-2.0, 0.0))
