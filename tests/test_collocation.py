"""Hermite–Simpson collocation through CasADi/IPOPT (the [opt] extra): the symbolic fields
against the models' compiled integrators, fourth-order convergence of the raw
collocation, and agreement of the polished gaits with single shooting."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from slip_envs.agents.policy import LinearPolicy  # noqa: E402
from slip_envs.analysis.fixed_points import find_fixed_point  # noqa: E402
from slip_envs.models.hybrid import evaluate  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from reference_slip import reference_apex  # noqa: E402
from test_shooting import (  # noqa: E402
    AGREE,
    E_SLIP,
    HOPPER,
    REF_TOL,
    SLIP_MODEL,
    _cycles,
    _pd_gains,
    _scaled,
    _touchdown_model,
)


def _casadi_eval(fn, s, u):
    """fn written against xp, built symbolically in CasADi and evaluated at (s, u)."""
    S = ca.SX.sym("s", len(s))
    U = ca.SX.sym("u", len(u))
    out = fn([S[i] for i in range(len(s))], [U[j] for j in range(len(u))], ca)
    expr = ca.vertcat(*out) if isinstance(out, (list, tuple)) else out
    f = ca.Function("f", [S, U], [expr])
    return np.asarray(f(s, u), dtype=np.float64).reshape(-1)


@pytest.mark.parametrize("case", list(_cycles()), ids=lambda c: c[0])
def test_symbolic_fields_and_events_match_the_compiled_flows(case):
    """At random states: the CasADi field equals the numeric one, and both equal the
    time derivative of the model's compiled flow (a Richardson difference quotient of
    the flow over 1e-6 time units: error ~1e-10); guards, transitions and the section
    embedding agree between CasADi and floats."""
    _, model, cyc, x, u = case
    rng = np.random.default_rng(3)
    guess = cyc.guess(x, u)
    for ph, (s0, T) in zip(cyc.phases, guess):
        for t in rng.uniform(0.1, 0.9, 3) * T:
            s = ph.flow(s0, t, u).state
            f_num = evaluate(ph.field, s, u)
            np.testing.assert_allclose(_casadi_eval(ph.field, s, u), f_num, rtol=1e-13,
                                       atol=1e-12)
            h = 1e-6 * cyc.time_unit
            d1 = ph.flow(s, h, u).state - s
            d2 = ph.flow(s, 2 * h, u).state - s
            quotient = (4 * d1 - d2) / (2 * h)
            scale = np.asarray(ph.units) / cyc.time_unit  # natural unit of each rate
            assert np.max(np.abs(f_num - quotient) / scale) < 1e-7
            for fn in (ph.guard, ph.transition):
                np.testing.assert_allclose(_casadi_eval(fn, s, u),
                                           np.atleast_1d(evaluate(fn, s, u)), rtol=1e-14,
                                           atol=1e-14)
    np.testing.assert_allclose(_casadi_eval(cyc.start, x, u), evaluate(cyc.start, x, u),
                               atol=1e-15)


def test_raw_collocation_converges_at_fourth_order():
    """The unpolished Hermite–Simpson gait approaches the true one like h^4: doubling
    the stance mesh divides the error by ~16."""
    beta = [math.radians(68.0)]
    x0 = SLIP_MODEL.state_from_energy(0.95, E_SLIP)
    errs = []
    for mesh in (4, 8):
        fp = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, method="collocation",
                              segments=1, mesh=mesh)
        assert fp.converged and fp.solver == "collocation"
        assert fp.solver_info["ipopt_status"] == "Solve_Succeeded"
        assert fp.solver_info["mesh"] == [1, mesh, 1]
        errs.append(fp.solver_info["collocation_error"])
    assert 12.0 < errs[0] / errs[1] < 20.0


def _agree(ss, co):
    assert ss.converged and co.converged, (ss.failure, co.failure)
    assert _scaled(co.state, ss.state) <= AGREE and _scaled(co.action, ss.action) <= AGREE
    assert co.stable == ss.stable
    np.testing.assert_allclose(np.sort_complex(co.multipliers), np.sort_complex(ss.multipliers),
                               rtol=1e-6, atol=1e-6)
    assert co.solver_info["collocation_error"] < 1e-5  # the default mesh, before the polish


@pytest.mark.parametrize("beta_deg, y0, stable", [(68.0, 0.95, True), (67.0, 1.2, False),
                                                  (70.0, 0.95, False)])
def test_slip_apex_collocation_agrees(beta_deg, y0, stable):
    beta = [math.radians(beta_deg)]
    x0 = SLIP_MODEL.state_from_energy(y0, E_SLIP)
    ss = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP)
    co = find_fixed_point(SLIP_MODEL, x0, beta, energy=E_SLIP, method="collocation")
    _agree(ss, co)
    assert co.stable is stable
    ref = reference_apex(co.state, beta[0])
    assert _scaled(ref.state, co.state) <= REF_TOL


def test_slip_touchdown_collocation_from_where_single_shooting_cannot_start():
    model = _touchdown_model(70.5)
    beta = [math.radians(70.5)]
    co = find_fixed_point(model, [0.05], beta, method="collocation")
    ss = find_fixed_point(model, [0.0], beta)
    _agree(ss, co)
    assert not co.stable


@pytest.mark.parametrize("which", ["pd", "p"])
def test_hopper_collocation_agrees(which):
    kp, kd = _pd_gains()
    pol = LinearPolicy([0.1, 0.0, 1.2], [0.0], [[kp, kd if which == "pd" else 0.0, 0.0]])
    ss = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol)
    co = find_fixed_point(HOPPER, [0.0, 0.3, 1.0], policy=pol, method="collocation")
    _agree(ss, co)
    assert co.stable is (which == "pd")


def test_collocation_options_are_checked():
    with pytest.raises(ValueError, match="mesh must be an integer"):
        find_fixed_point(SLIP_MODEL, [1.0, 5.0], [1.2], energy=E_SLIP, method="collocation",
                         mesh=0)
