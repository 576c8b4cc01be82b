"""The SLIP accuracy contract over wide ranges, against the scipy reference.

Contract (models/base.py, docs/models.md): the next section state agrees with a tight
DOP853 reference (rtol = atol = 1e-12, events located) to 1e-9 relative, measured as
max_i |x_i - x_ref_i| / max(|x_ref_i|, u_i) with u = (l0, sqrt(g l0)); the outcome
name agrees; conservative strides conserve energy to 1e-9 of max(|E|, m g l0).

Ranges: k l0/(m g) from 2 to 1e3, touchdown speeds up to 10 omega l0, beta in
(0.05, pi - 0.05), apexes from grazing (just above l0 sin beta) to 50 l0 above it.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from reference_slip import reference_apex, reference_touchdown
from slip_envs.models import SLIP, SLIPParams, SLIPTouchdown

REL = 1e-9  # the accuracy contract [relative]
G = 9.81  # [m/s²]
N_APEX = 260  # random apex strides compared with the reference
N_TOUCHDOWN = 80  # random touchdown-section strides compared with the reference


def random_case(rng: np.random.Generator):
    """Parameters, apex state and beta spread over the contract's ranges."""
    krel = 10 ** rng.uniform(math.log10(2.0), 3.0)  # k l0 / (m g)
    m = 10 ** rng.uniform(0.0, 2.0)  # [kg]
    l0 = 10 ** rng.uniform(-0.3, 0.3)  # [m]
    p = SLIPParams(m=m, k=krel * m * G / l0, l0=l0, g=G)
    beta = rng.uniform(0.05, math.pi - 0.05)
    drop = l0 * (10 ** rng.uniform(-8.0, math.log10(50.0)))  # apex above touchdown [m]
    v_max = 10.0 * p.omega * l0  # largest touchdown speed [m/s]
    vy = math.sqrt(2.0 * G * drop)
    if vy >= v_max:
        vy = v_max * rng.uniform(0.5, 1.0)
        drop = vy * vy / (2.0 * G)
    vx_max = math.sqrt(v_max**2 - vy**2)
    vx = vx_max * 10 ** rng.uniform(-3.0, 0.0)
    return p, np.array([l0 * math.sin(beta) + drop, vx]), beta


def relative_error(p: SLIPParams, x: np.ndarray, ref: np.ndarray) -> float:
    unit = np.array([p.l0, math.sqrt(p.g * p.l0)])
    return float(np.max(np.abs(x - ref) / np.maximum(np.abs(ref), unit)))


def test_apex_strides_match_the_reference_over_wide_ranges():
    rng = np.random.default_rng(2024)
    outcomes = Counter()
    worst_state = worst_energy = worst_end = 0.0
    for _ in range(N_APEX):
        p, x, beta = random_case(rng)
        model = SLIP(p)
        s = model.stride(x, np.array([beta]))
        ref = reference_apex(x, beta, p.m, p.k, p.l0, p.g, t_cap=model.stance_time_cap)
        assert s.failure == ref.failure, (p, x.tolist(), beta, s.failure, ref.failure)
        outcomes[s.failure] += 1
        if ref.stance_end is not None and ref.failure != "no_touchdown":
            # the stance end (liftoff or failure event) is located: compare the states
            end = np.array(s.info["stance_end"])
            ref_end = np.array(ref.stance_end)
            unit = np.array([p.l0, p.l0, math.sqrt(p.g * p.l0), math.sqrt(p.g * p.l0)])
            worst_end = max(worst_end, float(np.max(np.abs(end - ref_end)
                                                    / np.maximum(np.abs(ref_end), unit))))
        if s.failure is None:
            worst_state = max(worst_state, relative_error(p, s.state, ref.state))
            e0, e1 = model.energy(x), model.energy(s.state)
            worst_energy = max(worst_energy, abs(e1 - e0) / max(abs(e0), p.m * p.g * p.l0))
    assert worst_state <= REL
    assert worst_end <= REL
    assert worst_energy <= REL
    # the sample reaches every outcome of the stance
    for reason in (None, "fell", "reversed", "no_flight", "no_touchdown"):
        assert outcomes[reason] >= 5, outcomes


def test_touchdown_strides_match_the_reference_over_wide_ranges():
    rng = np.random.default_rng(2025)
    compared = 0
    for _ in range(N_TOUCHDOWN):
        p, x, beta = random_case(rng)
        vy = math.sqrt(2.0 * G * (x[0] - p.l0 * math.sin(beta)))
        speed, delta = math.hypot(x[1], vy), math.atan2(vy, x[1])
        model = SLIPTouchdown(p, speed=speed)
        s = model.stride(np.array([delta]), np.array([beta]))
        ref = reference_touchdown(delta, speed, beta, p.m, p.k, p.l0, p.g,
                                  t_cap=model.stance_time_cap)
        assert s.failure == ref.failure, (p, speed, delta, beta)
        if s.failure is None:
            compared += 1
            assert abs(s.state[0] - ref.state[0]) <= REL * max(abs(ref.state[0]), 1.0)
            assert s.t_stance == pytest.approx(ref.t_stance, rel=REL)
            assert s.t_flight == pytest.approx(ref.t_flight, rel=REL)
    assert compared >= 5


def test_ordinary_gaits_never_refine():
    """The smoothness claim of the kernels' docstring: no stride of the human runner
    with y in [0.9, 1.3] m, vx in [2, 8] m/s and beta in [55, 80] deg halves a step or
    restarts its stance, so the map is one smooth formula there."""
    model = SLIP()
    rng = np.random.default_rng(7)
    n = 20_000
    states = np.column_stack([rng.uniform(0.9, 1.3, n), rng.uniform(2.0, 8.0, n)])
    actions = np.deg2rad(rng.uniform(55.0, 80.0, (n, 1)))
    b = model.stride_batch(states, actions)
    assert b.ok.sum() > n // 2
    assert (b.info["refinements"] == 0).all()


def test_refinement_reaches_the_tolerance_where_the_base_step_does_not():
    """Deep compressions refine: they come out accurate, not failed."""
    p = SLIPParams(k=1_600.0)  # k l0/(m g) = 2
    model = SLIP(p)
    rng = np.random.default_rng(8)
    n = 400
    beta = rng.uniform(1.3, 1.55, n)
    states = np.column_stack([np.sin(beta) + rng.uniform(0.5, 3.0, n), rng.uniform(0.5, 3, n)])
    b = model.stride_batch(states, beta[:, None])
    refined = np.flatnonzero(b.info["refinements"] > 0)
    assert refined.size >= 10
    assert not (b.code == 6).any()  # no integration_failed
    for i in refined[:6]:
        ref = reference_apex(states[i], beta[i], p.m, p.k, p.l0, p.g,
                             t_cap=model.stance_time_cap)
        assert b.failure[i] == ref.failure
        if ref.failure is None:
            assert relative_error(p, b.state[i], ref.state) <= REL
        else:
            assert b.t_stance[i] == pytest.approx(ref.t_stance, rel=REL)
