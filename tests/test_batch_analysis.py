"""Analysis on stride_batch (issue 14, item 4): every routine gives identical results
through a model's ``stride_batch`` and through single strides.

Three versions of each model: the model itself (SLIP's compiled batch once it has one;
the hopper's), ``Loop*`` without the batch ability (``stride_batch = None``: the
per-stride fallback) and ``Fake*`` whose ``stride_batch`` loops over ``stride`` (the batch
path of the analysis on any model). Every stride of the three is the same, so the
results must be equal bit for bit, not just close.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from slip_envs.analysis import sweeps
from slip_envs.analysis.engines import batch_strides, has_batch, loop_strides
from slip_envs.analysis.fixed_points import find_fixed_points
from slip_envs.analysis.robustness import (basin_grid, basin_line, max_step_height, rollout,
                                           rollouts, terrain_survival)
from slip_envs.analysis.sweeps import SLIPApexSweep, SLIPTouchdownSweep, stability_map
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown
from slip_envs.models.hopper import HopperParams, ImpulseHopper, SpringHopper
from slip_envs.models.base import HasStrideBatch, StrideBatch

K_GRID = np.linspace(5_000.0, 40_000.0, 100)  #: the benchmark's stiffness grid [N/m]
BETA_GRID = np.deg2rad(np.linspace(50.0, 80.0, 100))  #: and its angles [rad]


def _fake_batch(cls):
    class Fake(cls):
        """stride_batch by a loop over stride: the analysis' batch path on any model."""

        calls: list[int] = []

        def stride_batch(self, states, actions, grounds=None) -> StrideBatch:
            Fake.calls.append(len(states))
            return loop_strides(_Unwrapped(self, cls), states, actions, grounds)
    return _named_as(Fake, cls)


class _Unwrapped:
    """``model`` with its class's own ``stride`` (not a wrapper a sweep put on the
    instance to count strides: a fake batch's strides are counted once, as a batch)."""

    def __init__(self, model, cls):
        self.model, self.cls = model, cls

    def stride(self, *a, **k):
        return self.cls.stride(self.model, *a, **k)


def _named_as(sub, cls):
    """The subclass under its parent's class name (the exact linearizations of
    analysis.linearize were once found by class name)."""
    sub.__name__ = cls.__name__
    return sub


def _loop(cls):
    class Loop(cls):
        stride_batch = None  # no batch ability: the per-stride path
    return _named_as(Loop, cls)


LoopSLIP = _loop(SLIP)
LoopSLIPTouchdown = _loop(SLIPTouchdown)
LoopImpulseHopper = _loop(ImpulseHopper)
LoopSpringHopper = _loop(SpringHopper)


FakeSLIP = _fake_batch(SLIP)
FakeSLIPTouchdown = _fake_batch(SLIPTouchdown)
FakeImpulseHopper = _fake_batch(ImpulseHopper)


class _Apex(SLIPApexSweep):
    def model(self, r, c):
        return type(self).cls(SLIPParams(m=self.m, k=float(r), l0=self.l0, g=self.g))


class LoopApex(_Apex):
    cls = LoopSLIP


class FakeApex(_Apex):
    cls = FakeSLIP


class _Touchdown(SLIPTouchdownSweep):
    def model(self, r, c):
        from slip_envs.analysis.dimensionless import source_si_params

        return type(self).cls(source_si_params(float(r), self.g_tilde), speed=1.0)


class LoopTouchdown(_Touchdown):
    cls = LoopSLIPTouchdown


class FakeTouchdown(_Touchdown):
    cls = FakeSLIPTouchdown


def test_the_three_versions_have_the_right_abilities():
    assert not has_batch(LoopSLIP()) and not isinstance(LoopSLIP(), HasStrideBatch)
    assert has_batch(FakeSLIP()) and isinstance(FakeSLIP(), HasStrideBatch)
    assert has_batch(ImpulseHopper()) and not has_batch(LoopImpulseHopper())


def _same_map(a, b):
    assert np.array_equal(a.n_fixed, b.n_fixed)
    assert np.array_equal(a.n_stable, b.n_stable)
    assert np.array_equal(a.max_abs, b.max_abs, equal_nan=True)
    assert a.points == b.points  # every state, multiplier, residual, period bit for bit
    assert a.strides == b.strides


@pytest.fixture(scope="module")
def fold_edge_maps():
    """A 6 x 6 patch of the benchmark grid on the left edge of the stable region
    (k 19.1-20.9 kN/m, beta 65.5-67.0 deg), where the gaits end at folds, refined."""
    ks, betas = K_GRID[40:46], BETA_GRID[51:57]
    FakeSLIP.calls.clear()
    out = {name: stability_map(spec, ks, betas, workers=1, progress=False)
           for name, spec in (("model", SLIPApexSweep()), ("loop", LoopApex()),
                              ("fake", FakeApex()))}
    out["fake_calls"] = list(FakeSLIP.calls)
    return out


def test_stability_map_identical_with_and_without_batch(fold_edge_maps):
    m = fold_edge_maps
    _same_map(m["model"], m["loop"])
    _same_map(m["fake"], m["loop"])
    assert m["model"].n_fixed.sum() > 0 and m["model"].stable.any()
    # a row's scan is one batch: 6 cells x 24 starts
    assert max(m["fake_calls"]) >= 6 * SLIPApexSweep().n_scan


def test_every_recorded_gait_is_periodic(fold_edge_maps):
    sm = fold_edge_maps["model"]
    for p in sm.points:
        s = SLIP(SLIPParams(k=p["row_value"])).stride(p["state"], p["action"])
        assert s.failure is None
        assert np.max(np.abs(s.state - p["state"])) <= 1e-8


def test_certain_folds_are_folds(fold_edge_maps):
    """The refinement skips the continuation where strides alone show the branch folds
    back before the neighbour; for each such task continuation gives nothing new."""
    sm = fold_edge_maps["model"]
    ks, betas = K_GRID[40:46], BETA_GRID[51:57]
    by_cell = {}
    for p in sm.points:
        by_cell.setdefault((p["row"], p["col"]), []).append(p)
    tasks = sweeps._refine_tasks(by_cell, ks, betas, set())
    certain = sweeps._folds_between(SLIPApexSweep(), tasks)
    assert sum(certain) >= 4
    for task, fold in zip(tasks, certain):
        if not fold:
            continue
        cell, nb, state, partner, _ = task
        for ii, jj, _, _, fp in sweeps.refine_segment(SLIPApexSweep(), cell, nb, state):
            assert (ii, jj) == cell[:2]  # the branch does not reach the neighbour
            assert any(sweeps.same_point(fp.state, q["state"]) for q in by_cell[(ii, jj)])
        # and the neighbour has no gait next to the pair
        assert not any(abs(q["state"][0] - state[0]) < 0.05 for q in by_cell.get(nb[:2], []))


def test_refinement_near_the_source_fold_identical_with_and_without_batch():
    ks = [17.84, 17.86, 17.88, 17.90, 17.92]  # test_continuation's near-fold cells
    beta = [math.radians(72.0)]
    a = stability_map(SLIPTouchdownSweep(g_tilde=0.46), ks, beta, workers=1, progress=False)
    b = stability_map(LoopTouchdown(g_tilde=0.46), ks, beta, workers=1, progress=False)
    c = stability_map(FakeTouchdown(g_tilde=0.46), ks, beta, workers=1, progress=False)
    _same_map(a, b)
    _same_map(c, b)
    assert a.n_fixed[:, 0].tolist() == [2, 2, 2, 2, 0]


def test_solve_cell_identical_with_and_without_batch():
    k, beta = 20_000.0, math.radians(68.0)
    a = sweeps.solve_cell(SLIPApexSweep(), k, beta)
    b = sweeps.solve_cell(LoopApex(), k, beta)
    assert len(a) == len(b) == 2
    for p, q in zip(a, b):
        assert np.array_equal(p.state, q.state) and np.array_equal(p.multipliers, q.multipliers)


# --- robustness --------------------------------------------------------------------------
def _gait(cls=SLIP):
    m = cls()
    E = m.energy([1.0, 5.0])
    (fp,) = [p for p in find_fixed_points(m, [[0.98, 5.0], [1.02, 5.0]], [math.radians(68)],
                                          energy=E) if p.stable]
    return m, fp, E


def test_basin_line_and_grid_identical_with_and_without_batch():
    out = {}
    for cls in (SLIP, LoopSLIP, FakeSLIP):
        m, fp, E = _gait(cls)
        ys = np.linspace(0.8, 1.6, 9)
        line = basin_line(m, fp.state, ys, "y", action=fp.action, energy=E, n_strides=30)
        grid = basin_grid(m, fp.state, np.linspace(0.97, 1.03, 3), np.linspace(5.0, 5.2, 3),
                          action=fp.action, n_strides=30)
        out[cls] = (line, grid)
    ref_line, ref_grid = out[LoopSLIP]
    assert (ref_line.code == 1).any() and (ref_line.code == -1).any()  # both outcomes occur
    for line, grid in out.values():
        for a, b in ((line, ref_line), (grid, ref_grid)):
            assert np.array_equal(a.code, b.code)
            assert np.array_equal(a.strides, b.strides)
            assert np.array_equal(a.final, b.final, equal_nan=True)
            assert a.failures.tolist() == b.failures.tolist()


def test_rollouts_are_rollout_each():
    m, fp, _ = _gait()
    starts = np.array([fp.state, fp.state * [1.05, 1.0], [0.5, 5.0], fp.state * [0.9, 1.01]])
    grounds = np.random.default_rng(3).uniform(-0.004, 0.004, size=(4, 25))
    together = rollouts(m, starts, action=fp.action, n_strides=25, grounds=grounds)
    for x, g, r in zip(starts, grounds, together):
        alone = rollout(LoopSLIP(), x, action=fp.action, n_strides=25, grounds=g)
        assert r.failure == alone.failure
        assert np.array_equal(r.states, alone.states)
        assert np.array_equal(r.grounds, alone.grounds)
    assert any(r.failure for r in together) and any(r.failure is None for r in together)


def test_rollouts_with_a_policy_that_fails_on_some_states():
    """A policy's bad action fails its own run only, with rollout's message."""
    m, fp, _ = _gait()

    def policy(x):
        return [math.radians(68.0) if x[0] < 1.05 else math.nan]

    starts = np.array([fp.state, [1.08, 4.9]])
    together = rollouts(FakeSLIP(), starts, policy=policy, n_strides=5)
    for x, r in zip(starts, together):
        alone = rollout(LoopSLIP(), x, policy=policy, n_strides=5)
        assert r.failure == alone.failure and np.array_equal(r.states, alone.states)
    assert together[1].failure.startswith("invalid")


def test_terrain_and_steps_identical_with_and_without_batch():
    res = {}
    for cls in (SLIP, LoopSLIP, FakeSLIP):
        m, fp, _ = _gait(cls)
        t = terrain_survival(m, fp.state, action=fp.action, roughness=0.02, seeds=6,
                             max_strides=40)
        s = max_step_height(m, fp.state, action=fp.action, h_max=0.2, n_after=8,
                            resolution=1e-3)
        res[cls] = (t.strides.tolist(), t.failures, s.up, s.down, s.up_failure,
                    s.down_failure)
    assert res[SLIP] == res[LoopSLIP] == res[FakeSLIP]
    assert 0.0 < res[SLIP][2] < 0.2 and 0.0 < res[SLIP][3] <= 0.2


def test_hopper_basin_identical_with_and_without_batch():
    """The hopper's compiled batch against its single strides (impulse mode: the
    closed-form pitch map)."""
    outs = []
    for cls in (ImpulseHopper, LoopImpulseHopper):
        m = cls()
        x, u = m.nominal_state()
        b = basin_grid(m, x, np.linspace(-0.3, 0.3, 5), np.linspace(-2.0, 2.0, 5),
                       action=[0.02], n_strides=20)
        outs.append(b)
    assert np.array_equal(outs[0].code, outs[1].code)
    assert np.array_equal(outs[0].final, outs[1].final, equal_nan=True)
    assert outs[0].failures.tolist() == outs[1].failures.tolist()


# --- fixed points and the batch helpers ----------------------------------------------------
def test_find_fixed_points_screens_starts_in_one_batch():
    beta = [math.radians(68.0)]
    E = SLIP().energy([1.0, 5.0])
    starts = np.column_stack([np.linspace(0.9, 1.2, 16), np.full(16, 5.0)])
    FakeSLIP.calls.clear()
    a = find_fixed_points(FakeSLIP(), starts, beta, energy=E)
    assert FakeSLIP.calls and FakeSLIP.calls[0] == 16  # the screen: one batch of all starts
    b = find_fixed_points(LoopSLIP(), starts, beta, energy=E)
    assert len(a) == len(b) == 2
    for p, q in zip(a, b):
        assert np.array_equal(p.state, q.state) and p.stable == q.stable
    # keep_failed returns every start's result, screened or not
    c = find_fixed_points(FakeSLIP(), starts, beta, energy=E, keep_failed=True)
    assert len(c) == len(find_fixed_points(LoopSLIP(), starts, beta, energy=E,
                                           keep_failed=True))


def test_batch_strides_matches_single_strides_on_the_hopper():
    m = SpringHopper(HopperParams(vertical="spring"))
    x, u = m.nominal_state()
    X = x + np.outer(np.linspace(-1.0, 1.0, 7), [0.2, 1.0, 0.3])
    U = np.tile(u, (7, 1)) + np.linspace(-0.05, 0.05, 7)[:, None]
    G = np.linspace(-0.02, 0.02, 7)
    b = batch_strides(m, X, U, G)
    lb = batch_strides(LoopSpringHopper(m.params), X, U, G)
    assert np.array_equal(b.state, lb.state, equal_nan=True)
    assert np.array_equal(b.code, lb.code)
    assert np.array_equal(b.t_stance, lb.t_stance, equal_nan=True)


def test_fd_jacobians_are_one_batch_and_identical():
    """Finite-difference Jacobians: 1 + 2n + 2m strides in one stride_batch call, the same
    numbers as stride by stride, one-sided next to a failure edge too."""
    from slip_envs.analysis.linearize import action_jacobian, linearize

    beta = math.radians(68.0)
    y_edge = math.sin(beta) + 5e-6  # 1e-5 lower fails (the foot would start below ground)
    for x in ([1.0, 5.0], [y_edge, 5.0]):
        FakeSLIP.calls.clear()
        P, Jx, Ju = linearize(FakeSLIP(), x, [beta], method="fd")
        assert FakeSLIP.calls == [1 + 2 * 2 + 2 * 1]
        P2, Jx2, Ju2 = linearize(LoopSLIP(), x, [beta], method="fd")
        assert np.array_equal(P, P2) and np.array_equal(Jx, Jx2) and np.array_equal(Ju, Ju2)
        assert np.isfinite(Jx).all()
        Ja = action_jacobian(FakeSLIP(), x, [beta], step=1e-4, method="fd")
        assert np.array_equal(Ja, action_jacobian(LoopSLIP(), x, [beta], step=1e-4, method="fd"))
    # the exact linearization agrees with these differences (independent check)
    _, Jex, _ = linearize(SLIP(), [1.0, 5.0], [beta])
    _, Jfd, _ = linearize(SLIP(), [1.0, 5.0], [beta], method="fd")
    np.testing.assert_allclose(Jfd, Jex, rtol=1e-5, atol=1e-6)
    # the hopper's compiled batch against its single strides
    p = HopperParams(vertical="spring")
    m = SpringHopper(p)
    x, u = m.nominal_state()
    x = x + [0.05, -0.3, 0.0]
    a = linearize(m, x, u, method="fd", ground=0.01)
    b = linearize(LoopSpringHopper(p), x, u, method="fd", ground=0.01)
    for ma, mb in zip(a, b):
        assert np.array_equal(ma, mb)


def test_stacked_classification_is_classify_multipliers():
    """sweeps._classify_many (stacked eigenvalues and QR) against
    stability.classify_multipliers one matrix at a time, with and without an invariant."""
    from slip_envs.analysis.stability import classify_multipliers

    rng = np.random.default_rng(11)
    for n in (1, 2, 3):
        J = rng.normal(size=(40, n, n))
        G = rng.normal(size=(40, n))
        for inv in (G, None):
            got = sweeps._classify_many(J, inv)
            for i, (lam, mask, nontriv, max_abs, stable) in enumerate(got):
                ref = classify_multipliers(J[i], invariants=None if inv is None else [inv[i]])
                np.testing.assert_allclose(lam, ref.multipliers, rtol=1e-12, atol=1e-12)
                assert np.array_equal(mask, ref.trivial)
                np.testing.assert_allclose(nontriv, ref.nontrivial, rtol=1e-12, atol=1e-12)
                assert max_abs == pytest.approx(ref.max_abs, rel=1e-12, abs=1e-14)
                assert stable == ref.stable


def test_gaits_without_newton_are_find_fixed_points_gaits():
    """A map's bracket roots at Newton's tolerance become fixed points without Newton;
    find_fixed_point from the same state agrees (state, multiplier, stability, period)."""
    from slip_envs.analysis.fixed_points import find_fixed_point

    spec = SLIPApexSweep()
    for k, beta in ((20_000.0, 68.0), (12_000.0, 60.0), (30_000.0, 72.0)):
        for fp in sweeps.solve_cell(spec, k, math.radians(beta)):
            ref = find_fixed_point(spec.model(k, 0.0), fp.state, fp.action,
                                   energy=spec.total_energy)
            assert ref.converged and fp.converged
            np.testing.assert_allclose(fp.state, ref.state, rtol=0, atol=1e-10)
            np.testing.assert_allclose(fp.nontrivial, ref.nontrivial, atol=1e-8)
            assert fp.stable == ref.stable
            assert fp.stride["period"] == pytest.approx(ref.stride["period"], rel=1e-9)
            assert fp.energy == pytest.approx(ref.energy, rel=1e-12)


def test_worker_processes_start_safely_after_numba_threads_ran(tmp_path):
    """A fork while no numba thread has run here (quick); after a threaded batch ran in
    this process (its OpenMP pool does not survive a fork) the workers come from a fork
    server, and a two-worker map still works. In a fresh interpreter."""
    import subprocess
    import sys
    import textwrap

    script = tmp_path / "fork_check.py"
    script.write_text(textwrap.dedent("""
        import multiprocessing, numpy as np
        from slip_envs.analysis.engines import numba_threading_layer, process_context
        from slip_envs.analysis.sweeps import SLIPApexSweep, stability_map
        from slip_envs.models import SLIP
        if __name__ == "__main__":
            fork = "fork" in multiprocessing.get_all_start_methods()
            before = process_context().get_start_method()
            SLIP().stride_batch(np.tile([1.0, 5.0], (8192, 1)), np.full((8192, 1), 1.18))
            layer = numba_threading_layer()
            after = process_context().get_start_method()
            sm = stability_map(SLIPApexSweep(), [20000.0], np.deg2rad([66.0, 68.0]),
                               workers=2, progress=False, refine=False)
            print(fork, before, layer, after, int(sm.stable.sum()))
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    fork, before, layer, after, stable = out.stdout.split()
    if fork == "True":
        assert before == "fork"
        if layer not in ("tbb", "workqueue"):
            assert after in ("forkserver", "spawn")
    assert int(stable) >= 1
