"""Robustness: basins against the fixed points, step tolerance edges, terrain via model and env."""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.agents.policy import FunctionPolicy
from slip_envs.analysis.fixed_points import find_fixed_points
from slip_envs.analysis.robustness import (
    basin_grid,
    basin_line,
    max_step_height,
    rollout,
    terrain_survival,
)
from slip_envs.models import SLIP, SLIPParams

P = SLIPParams()
MODEL = SLIP(P)
E = MODEL.energy([1.0, 5.0])
BETA = np.deg2rad(68.0)


@pytest.fixture(scope="module")
def branches():
    ys = np.linspace(P.l0 * math.sin(BETA) + 1e-6, 2.2, 30)
    fps = find_fixed_points(MODEL, np.column_stack([ys, np.full_like(ys, 5.0)]), [BETA], energy=E)
    stable = next(fp for fp in fps if fp.stable)
    unstable = next(fp for fp in fps if not fp.stable)
    return stable, unstable


def test_basin_line_ends_at_the_unstable_fixed_point(branches):
    stable, unstable = branches
    ys = np.linspace(P.l0 * math.sin(BETA) + 1e-4, 1.6, 80)
    b = basin_line(MODEL, stable.state, ys, "y", action=[BETA], energy=E, n_strides=200,
                   target=stable.state)
    lo, hi = b.interval(stable.state[0])
    dy = ys[1] - ys[0]
    # on the energy level the map is 1-D: the basin of the stable gait reaches up to the
    # unstable one (lambda > 1 there), and every start above it fails
    assert hi <= unstable.state[0] < hi + dy
    assert lo == pytest.approx(ys[0])
    above = ys > unstable.state[0]
    assert (b.outcome[above] == "failed").all()
    assert set(b.failures[above]) <= {"no_touchdown", "no_flight", "reversed", "fell"}


def test_basin_grid_off_level_converges_to_gait_of_its_own_energy():
    ys = np.linspace(0.95, 1.1, 4)
    vxs = np.linspace(4.9, 5.2, 4)
    g = basin_grid(MODEL, [1.0, 5.0], ys, vxs, ("y", "vx"), action=[BETA], n_strides=200,
                   tol=1e-9)
    assert g.code.shape == (4, 4)
    assert g.converged.any()
    for i, j in zip(*np.nonzero(g.converged)):
        x0 = np.array([ys[i], vxs[j]])
        xf = g.final[i, j]
        assert MODEL.energy(xf) == pytest.approx(MODEL.energy(x0), rel=1e-9)
        np.testing.assert_allclose(MODEL.stride(xf, [BETA]).state, xf, atol=1e-8)


def test_max_step_edges_are_sharp(branches):
    stable, _ = branches
    st = max_step_height(MODEL, stable.state, action=[BETA], h_max=0.4, n_after=15,
                         resolution=1e-5)
    assert 0 < st.up < 0.4 and 0 < st.down < 0.4
    # a step up by h needs the apex above the new touchdown height: h < y* - l0 sin(beta)
    assert st.up <= stable.state[0] - P.l0 * math.sin(BETA) + 1e-5
    ok = lambda h: rollout(MODEL, stable.state, action=[BETA], n_strides=16,
                           grounds=[h] * 16).failure is None
    assert ok(st.up) and not ok(st.up + 2e-5)
    assert ok(-st.down) and not ok(-st.down - 2e-5)
    assert st.up_failure is not None and st.down_failure is not None


def test_terrain_model_and_env_agree_and_flat_survives(branches):
    stable, _ = branches
    a = terrain_survival(MODEL, stable.state, action=[BETA], roughness=0.005, seeds=[0, 1, 2],
                         max_strides=40)
    b = terrain_survival(None, stable.state, action=[BETA], roughness=0.005, seeds=[0, 1, 2],
                         max_strides=40, env_id="slip_envs/SLIP-v0")
    # the env draws each stance's ground from U(-r, r) with the same generator stream
    np.testing.assert_array_equal(a.strides, b.strides)
    flat = terrain_survival(MODEL, stable.state, action=[BETA], roughness=0.0, seeds=3,
                            max_strides=50)
    assert flat.survived_all == 1.0 and flat.mean == 50
    rough = terrain_survival(MODEL, stable.state, action=[BETA], roughness=0.05, seeds=5,
                             max_strides=50)
    assert rough.mean < 50


def test_policy_and_errors(branches):
    stable, _ = branches
    pol = FunctionPolicy(lambda x: np.array([BETA]))
    a = terrain_survival(MODEL, stable.state, policy=pol, roughness=0.005, seeds=2, max_strides=30)
    b = terrain_survival(MODEL, stable.state, action=[BETA], roughness=0.005, seeds=2,
                         max_strides=30)
    np.testing.assert_array_equal(a.strides, b.strides)
    with pytest.raises(ValueError, match="exactly one"):
        terrain_survival(MODEL, stable.state, roughness=0.01)
    with pytest.raises(ValueError, match="roughness"):
        terrain_survival(MODEL, stable.state, action=[BETA], roughness=-1.0)
    with pytest.raises(ValueError, match="unknown state coordinate"):
        basin_line(MODEL, stable.state, [1.0], "z", action=[BETA])
