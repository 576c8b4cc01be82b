"""Stability maps: every recorded gait is periodic, published SLIP facts, executors, files."""
from __future__ import annotations

import json
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.analysis.sweeps import SLIPApexSweep, SLIPTouchdownSweep, solve_cell, stability_map
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown

SPEC = SLIPApexSweep()  # m = 80 kg, l0 = 1 m, E of a 1 m apex at 5 m/s
KS = np.array([10_000.0, 20_000.0, 30_000.0])
BETAS = np.deg2rad([58.0, 64.0, 68.0, 70.0, 72.0])


@pytest.fixture(scope="module")
def small_map():
    return stability_map(SPEC, KS, BETAS, workers=1, progress=False)


def test_recorded_fixed_points_are_periodic(small_map):
    assert small_map.points
    for p in small_map.points:
        m = SLIP(SLIPParams(m=SPEC.m, k=p["row_value"], l0=SPEC.l0, g=SPEC.g))
        s = m.stride(np.array(p["state"]), np.array([p["col_value"]]))
        assert s.failure is None
        np.testing.assert_allclose(s.state, p["state"], atol=1e-8)
        assert m.energy(p["state"]) == pytest.approx(SPEC.total_energy, rel=1e-12)
        assert p["stable"] == (p["max_abs"] < 1)


def test_published_facts_in_the_map(small_map):
    i = 1  # k = 20 kN/m
    col = {round(math.degrees(b)): j for j, b in enumerate(BETAS)}
    assert small_map.stable[i, col[68]]  # 68 deg stable
    assert small_map.n_fixed[i, col[64]] == 0  # too flat: no periodic gait
    assert small_map.n_fixed[i, col[70]] > 0 and not small_map.stable[i, col[70]]
    # Seyfarth's J-shape: stiffer legs need steeper angles (stable bands near 56.5-59 deg
    # at 10 kN/m, 66.5-68.5 at 20 kN/m, 71-72.5 at 30 kN/m)
    assert small_map.stable[0, col[58]] and not small_map.stable[0, col[68]]
    assert small_map.stable[2, col[72]] and not small_map.stable[2, col[68]]
    assert small_map.max_abs[i, col[68]] == pytest.approx(0.1613, abs=1e-3)


def test_executor_results_match_serial(small_map):
    with ThreadPoolExecutor(max_workers=2) as ex:
        par = stability_map(SPEC, KS, BETAS, executor=ex, chunk_rows=1, progress=False)
    np.testing.assert_array_equal(par.n_fixed, small_map.n_fixed)
    np.testing.assert_array_equal(par.stable, small_map.stable)
    np.testing.assert_allclose(par.max_abs, small_map.max_abs, atol=1e-9, equal_nan=True)
    assert par.meta["tasks"] == 3


def test_default_process_pool_two_workers():
    sm = stability_map(SPEC, KS[1:2], BETAS[2:4], progress=False)
    assert sm.meta["workers"] == 2
    assert sm.stable[0, 0] and not sm.stable[0, 1]
    assert sm.strides > 0


def test_continuation_finds_the_same_points():
    ks = np.array([20_000.0])
    betas = np.deg2rad(np.linspace(66.5, 69.5, 7))
    a = stability_map(SPEC, ks, betas, workers=1, progress=False, continuation=True)
    b = stability_map(SPEC, ks, betas, workers=1, progress=False, continuation=False)
    np.testing.assert_array_equal(a.n_fixed, b.n_fixed)
    np.testing.assert_allclose(a.max_abs, b.max_abs, atol=1e-8)


def test_touchdown_sweep_matches_apex_multipliers():
    # the source's sweep: in its units (m = l0 = 1, touchdown speed 1), at the k~, g~ of
    # the human runner's 68-deg gait, the touchdown map has the apex map's multiplier
    p = SLIPParams()
    m = SLIP(p)
    beta = np.deg2rad(68.0)
    fp = find_fixed_point(m, [1.0, 5.0], [beta], energy=m.energy([1.0, 5.0]))
    v = math.sqrt(fp.state[1] ** 2 + 2 * p.g * (fp.state[0] - p.l0 * math.sin(beta)))
    k_t, g_t = p.k * p.l0**2 / (p.m * v**2), p.g * p.l0 / v**2
    spec = SLIPTouchdownSweep(g_tilde=g_t)
    cell = solve_cell(spec, k_t, beta)
    stable = [q for q in cell if q.stable]
    assert len(stable) == 1
    assert stable[0].nontrivial[0] == pytest.approx(fp.nontrivial[0], abs=1e-6)
    assert isinstance(spec.model(k_t, beta), SLIPTouchdown)


def test_save_and_plot(small_map, tmp_path):
    files = small_map.save(tmp_path / "map")
    with np.load(files["npz"]) as z:
        np.testing.assert_array_equal(z["stable"], small_map.stable)
        assert z["point_state"].shape == (len(small_map.points), 2)
    data = json.loads(files["json"].read_text())
    assert data["summary"]["cells"] == KS.size * BETAS.size
    assert data["spec"]["kind"] == "SLIPApexSweep"
    assert len(data["points"]) == len(small_map.points)
    small_map.plot(tmp_path / "map.png")
    assert (tmp_path / "map.png").stat().st_size > 1000


def test_bad_arguments():
    with pytest.raises(ValueError, match="non-empty"):
        stability_map(SPEC, [], BETAS, workers=1, progress=False)
    with pytest.raises(ValueError, match="workers"):
        stability_map(SPEC, KS, BETAS, workers=0, progress=False)


def test_scan_uses_stride_batch_when_the_model_has_it():
    """A model with stride_batch (the HasStrideBatch ability) gets each row's scan in one
    batch (cells x starts), and the map is the same as with single strides."""
    from slip_envs.analysis.engines import loop_strides
    from slip_envs.models.base import HasStrideBatch
    from slip_envs.models.slip import SLIP, SLIPParams

    calls = []

    class BatchSLIP(SLIP):
        def stride_batch(self, states, actions, grounds=None):
            calls.append(len(states))
            return loop_strides(SLIP(self.params), states, actions, grounds)

    BatchSLIP.__name__ = "SLIP"  # the same linearization as SLIP's

    class BatchSweep(SLIPApexSweep):
        def model(self, r, c):
            return BatchSLIP(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))

    assert isinstance(BatchSLIP(), HasStrideBatch)
    ks, betas = [18_000.0, 22_000.0], np.deg2rad([66.5, 68.0, 69.5])
    plain = stability_map(SLIPApexSweep(), ks, betas, workers=1, progress=False)
    batched = stability_map(BatchSweep(), ks, betas, workers=1, progress=False)
    assert calls and max(calls) == len(betas) * SLIPApexSweep().n_scan
    assert np.array_equal(plain.n_fixed, batched.n_fixed)
    assert np.array_equal(plain.stable, batched.stable)
    assert np.array_equal(plain.max_abs, batched.max_abs, equal_nan=True)
    assert plain.points == batched.points
