"""Viability kernels and safe sets (issue 14, item 6), checked against the definition by
an independent, plain implementation; by strides from states inside (they keep going
under the safe actions) and outside (every action sequence tried fails); by the
hopper's symmetry; against vibly's qualitative SLIP result; with and without the batch;
and the CLI."""
from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from slip_envs.analysis.__main__ import main as cli
from slip_envs.analysis.viability import (StateGrid, hopper_viability, slip_grid,
                                          slip_viability, viability_kernel)
from slip_envs.models import SLIP, SLIPParams
from slip_envs.models.hopper import Hopper, HopperParams

RNG = np.random.default_rng(7)


@pytest.fixture(scope="module")
def slip200():
    """The benchmark's kernel: 200 apex heights x 200 touchdown angles at E(1 m, 5 m/s)."""
    return slip_viability()


@pytest.fixture(scope="module")
def hopper():
    return hopper_viability(n_theta=60, n_theta_dot=60, n_actions=21)


def _plain_kernel(model, edges, to_state, coord, actions):
    """The kernel and safe set by the definition, written out with single strides and
    Python sets (any dimension): a cell's image is the box of its vertices' successors,
    landing in every closed cell that the box meets."""
    d = len(edges)
    shape = tuple(len(e) - 1 for e in edges)
    succ = {}
    for node in itertools.product(*(range(len(e)) for e in edges)):
        x = to_state(np.array([edges[a][node[a]] for a in range(d)]))
        for j, u in enumerate(actions):
            s = model.stride(x, [u])
            y = None if s.failure is not None else coord(s.state)
            if y is not None and all(edges[a][0] <= y[a] <= edges[a][-1] for a in range(d)):
                succ[node, j] = y
    cells = list(itertools.product(*(range(n) for n in shape)))
    touched = {}
    for c in cells:
        for j in range(len(actions)):
            ys = [succ.get((tuple(c[a] + k[a] for a in range(d)), j))
                  for k in itertools.product((0, 1), repeat=d)]
            if any(y is None for y in ys):
                continue
            lo = np.min(ys, axis=0)
            hi = np.max(ys, axis=0)
            touched[c, j] = {t for t in cells if all(
                edges[a][t[a]] <= hi[a] and edges[a][t[a] + 1] >= lo[a] for a in range(d))}
    K = {c for c in cells if any((c, j) in touched for j in range(len(actions)))}
    while True:
        K2 = {c for c in K if any((c, j) in touched and touched[c, j] <= K
                                  for j in range(len(actions)))}
        if K2 == K:
            break
        K = K2
    safe = {(c, j) for (c, j), t in touched.items() if t <= K}
    return K, safe, shape


def _as_sets(res):
    cells = {tuple(int(i) for i in c) for c in np.argwhere(res.kernel)}
    safe = {(tuple(int(i) for i in c[:-1]), int(c[-1])) for c in np.argwhere(res.safe)}
    return cells, safe


def test_slip_kernel_is_the_definition_on_a_coarse_grid():
    model = SLIP()
    E = model.energy([1.0, 5.0])
    res = slip_viability(model, E, n_states=30, n_actions=25)
    grid = slip_grid(model, E, res.grid.edges[0])
    K, safe, _ = _plain_kernel(model, [res.grid.edges[0]],
                               lambda p: grid.to_states(p[None, :])[0], lambda s: s[:1],
                               res.actions)
    assert _as_sets(res) == (K, safe)
    assert 0 < len(K) < 30


def test_hopper_kernel_is_the_definition_on_a_coarse_grid():
    res = hopper_viability(n_theta=14, n_theta_dot=14, n_actions=9, theta_dot_max=2.5)
    K, safe, _ = _plain_kernel(Hopper(), list(res.grid.edges), lambda p: p, lambda s: s,
                               res.actions)
    assert _as_sets(res) == (K, safe)
    assert 0 < len(K) < 14 * 14


def test_states_in_the_slip_kernel_keep_going_under_safe_actions(slip200):
    """Any state of a kernel cell, any safe action of its cell: the stride succeeds and
    lands in a kernel cell again (the rule is conservative); 40 runs of 30 strides."""
    res, model = slip200, SLIP()
    E = res.meta["energy"]
    e = res.grid.edges[0]
    cells = np.flatnonzero(res.kernel)
    for _ in range(40):
        i = int(RNG.choice(cells))
        y = RNG.uniform(e[i], e[i + 1])
        x = np.array([y, math.sqrt(2 * (E / model.params.m - model.params.g * y))])
        for _ in range(30):
            betas = res.safe_actions((i,))
            assert betas.size
            s = model.stride(x, [RNG.choice(betas)])
            assert s.failure is None
            (i,) = res.grid.cell_of(s.state[:1][None, :])[0]
            assert i >= 0 and res.kernel[i]
            x = s.state


def _far_outside(kernel, margin=2):
    """Cells at least ``margin`` cells away from every kernel cell."""
    near = np.zeros_like(kernel)
    for idx in np.argwhere(kernel):
        sl = tuple(slice(max(0, k - margin), k + margin + 1) for k in idx)
        near[sl] = True
    return np.argwhere(~near)


def test_states_outside_the_slip_kernel_fail_whatever_the_actions(slip200):
    """From states well outside the kernel every sequence of three touchdown angles (20
    angles across the grid's range at each stride) fails within three strides."""
    res, model = slip200, SLIP()
    E = res.meta["energy"]
    e = res.grid.edges[0]
    outside = _far_outside(res.kernel)
    assert len(outside) >= 10
    betas = res.actions[::10]
    picks = outside[RNG.choice(len(outside), size=min(12, len(outside)), replace=False)]
    for (i,) in picks:
        y = RNG.uniform(e[i], e[i + 1])
        X = np.array([[y, math.sqrt(max(2 * (E / model.params.m - model.params.g * y), 0.0))]])
        for _ in range(3):  # every sequence, breadth first, by batches
            S = np.repeat(X, betas.size, axis=0)
            b = model.stride_batch(S, np.tile(betas, len(X))[:, None])
            X = b.state[b.ok]
            if not len(X):
                break
        assert not len(X), f"y = {y:.4f} m survives three strides"


def test_hopper_kernel_by_its_own_strides(hopper):
    """Inside: 30 runs of 60 strides, random safe dx, never leave the allowed pitch.
    Outside (2 cells away): 300 random dx sequences, full braking either way and no
    action all leave it within 40 strides. And the kernel is point-symmetric, as the
    pitch map is odd in (theta, theta_dot, dx)."""
    res, model = hopper, Hopper()
    (e0, e1) = res.grid.edges
    th_max, om_max = e0[-1], e1[-1]

    def inside_box(x):
        return abs(x[0]) <= th_max and abs(x[1]) <= om_max

    cells = np.argwhere(res.kernel)
    for _ in range(30):
        i, j = cells[RNG.integers(len(cells))]
        x = np.array([RNG.uniform(e0[i], e0[i + 1]), RNG.uniform(e1[j], e1[j + 1])])
        for _ in range(60):
            dxs = res.safe_actions((i, j))
            x = model.stride(x, [RNG.choice(dxs)]).state
            assert inside_box(x)
            i, j = res.grid.cell_of(x[None, :])[0]
            assert res.kernel[i, j]
    outside = _far_outside(res.kernel)
    seqs = [np.full(40, u) for u in (-res.actions[-1], 0.0, res.actions[-1])]
    seqs += [RNG.choice(res.actions, size=40) for _ in range(300)]
    U = np.array(seqs)
    for i, j in outside[RNG.choice(len(outside), size=15, replace=False)]:
        X = np.tile([RNG.uniform(e0[i], e0[i + 1]), RNG.uniform(e1[j], e1[j + 1])],
                    (len(U), 1))
        alive = np.ones(len(U), dtype=bool)
        for k in range(40):
            X = model.stride_batch(X, U[:, k:k + 1]).state
            alive &= (np.abs(X[:, 0]) <= th_max) & (np.abs(X[:, 1]) <= om_max)
        assert not alive.any()
    # symmetric up to the cells where round-off decides whether a box edge lying on a
    # cell edge touches it: those are on the kernel's boundary
    mirror = res.kernel[::-1, ::-1]
    both = res.kernel & mirror
    differ = np.argwhere(res.kernel ^ mirror)
    assert len(differ) <= 0.05 * res.kernel.sum()
    padded = np.pad(both, 1)
    for i, j in differ:
        assert not padded[i:i + 3, j:j + 3].all()  # a neighbour outside both
    # the impulse hopper's pitch map, closed form (notes eqs. 9-10) against the model
    p = model.params
    T = p.f * p.contact_time / (p.m * p.g)
    x1 = model.stride([0.1, 0.3], [0.02]).state
    b = -(p.f / p.I) * np.array([p.contact_time**2 / 2, p.contact_time])
    np.testing.assert_allclose(x1, [0.1 + T * 0.3, 0.3] + b * 0.02, rtol=1e-12)


def test_safe_touchdown_angles_widen_with_energy():
    """vibly's SLIP result (Heim & Sprowitz): the viable angles of attack widen with the
    energy. Here: the smallest safe beta (largest angle of attack 90 deg - beta) falls
    and the safe set grows from E = 1500 J to 2600 J."""
    spans, fractions = [], []
    for E in (1500.0, 1784.8, 2200.0, 2600.0):
        r = slip_viability(energy=E, n_states=60, n_actions=60)
        spans.append(math.degrees(r.safe_action_span()[0]))
        fractions.append(r.safe_fraction)
    assert all(a > b for a, b in zip(spans, spans[1:]))
    assert all(a < b for a, b in zip(fractions, fractions[1:]))


def test_slip_kernel_facts(slip200):
    res = slip200
    s = res.summary()
    assert s["strides"] == 201 * 200 and res.kernel.shape == (200,)
    # the periodic gait at 68 deg (apex ~1 m) is in the kernel with 68 deg safe
    i = res.grid.cell_of(np.array([[1.0]]))[0, 0]
    assert res.kernel[i]
    assert any(lo <= math.radians(68.0) <= hi for lo, hi in res.safe_ranges((i,)))
    # no apex below the lowest touchdown height of the grid's angles is viable
    assert not res.kernel[res.grid.centres[0] < math.sin(res.actions[0])].any()


def test_identical_with_and_without_the_batch():
    class LoopSLIP(SLIP):
        stride_batch = None

    a = slip_viability(SLIP(), n_states=40, n_actions=30)
    b = slip_viability(LoopSLIP(), n_states=40, n_actions=30)
    assert np.array_equal(a.safe, b.safe) and np.array_equal(a.feasible, b.feasible)
    assert np.array_equal(a.kernel, b.kernel)


def test_bad_input():
    with pytest.raises(ValueError, match="n_states"):
        slip_viability(n_states=1)
    with pytest.raises(ValueError, match="beta_range_deg"):
        slip_viability(beta_range_deg=(80.0, 20.0))
    with pytest.raises(ValueError, match="y_range"):
        slip_viability(y_range=(0.5, 10.0))
    with pytest.raises(ValueError, match="theta_max"):
        hopper_viability(theta_max=-1.0)
    with pytest.raises(ValueError, match="theta, theta_dot"):
        hopper_viability(Hopper(HopperParams(vertical="spring")))
    g = StateGrid(("y",), ("m",), (np.linspace(0.5, 2.0, 5),), lambda p: p, lambda s: s)
    with pytest.raises(ValueError, match="actions"):
        viability_kernel(SLIP(), g, [])
    with pytest.raises(ValueError, match="increasing"):
        StateGrid(("y",), ("m",), (np.array([1.0, 0.5]),), lambda p: p, lambda s: s)


def test_cli_writes_json_and_png(tmp_path, capsys):
    assert cli(["viability", "--n-states", "40", "--n-actions", "30", "--k", "15000",
                "--out", str(tmp_path / "s")]) == 0
    data = json.loads((tmp_path / "s" / "viability.json").read_text())
    assert data["summary"]["kernel_cells"] == sum(data["kernel"]) > 0
    assert data["state"]["units"] == ["m"] and data["action"]["unit"] == "rad"
    cell = data["kernel_cells"][0]
    assert cell["safe_ranges"] and cell["lo"][0] < cell["hi"][0]
    assert (tmp_path / "s" / "viability.png").stat().st_size > 10_000
    assert cli(["viability", "--model", "hopper", "--n-states", "20", "--n-actions", "9",
                "--out", str(tmp_path / "h")]) == 0
    data = json.loads((tmp_path / "h" / "viability.json").read_text())
    assert data["state"]["names"] == ["theta", "theta_dot"]
    assert "kernel cells" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli(["viability", "--n-states", "1", "--out", str(tmp_path / "x")])


def test_models_param_default_matches():
    assert SLIP().params == SLIPParams()
