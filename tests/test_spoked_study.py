"""The analysis on the flywheel SLIP and the spoked runner (fixed points, multipliers, the
family multiplier, stability maps, robustness) and the study (analysis/spoked_study.py),
checked against SLIP itself and against facts that do not come from these models."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from slip_envs.analysis import (basin_line, find_fixed_point, locate_bifurcation,
                                max_step_height, return_map_jacobian, stability_map,
                                terrain_survival)
from slip_envs.analysis.spoked_study import (SLIP_BAND_DEG, FlywheelApexSweep, SpokedSweep,
                                             family_check, figure_spoked_study, speed_intervals,
                                             study_energy)
from slip_envs.models import SLIP
from slip_envs.models.flywheel import FlywheelSLIP, FlywheelSLIPParams
from slip_envs.models.spoked import SpokedRunner, SpokedRunnerParams

DEG = math.pi / 180.0
E = study_energy()  # 1 m apex at 5 m/s, 80 kg: 1784.8 J


def test_study_energy_is_seyfarths():
    assert E == pytest.approx(80 * 9.81 * 1.0 + 0.5 * 80 * 25.0, rel=1e-15)


# --- fixed points and multipliers ---------------------------------------------------------
def test_zero_inertia_gait_and_multiplier_are_slips():
    """r_g = 0: the gait and its nontrivial multiplier are SLIP's (found by the same solver
    on the SLIP model); the spin adds an exact zero multiplier (it does not feed back)."""
    beta = 68 * DEG
    slip = find_fixed_point(SLIP(), [0.94, 5.1], [beta], energy=E)
    fly = FlywheelSLIP(FlywheelSLIPParams(r_g=0.0))
    fp = find_fixed_point(fly, fly.matched_state(0.94, E, beta), [beta], energy=E)
    assert fp.converged and slip.converged
    np.testing.assert_allclose(fp.state[:2], slip.state, rtol=1e-9)
    lam = np.sort_complex(fp.nontrivial)
    assert abs(lam[-1]) == pytest.approx(0.0, abs=1e-7)  # exact 0
    assert lam[0].real == pytest.approx(slip.nontrivial[0].real, abs=1e-7)
    assert fp.multipliers[fp.trivial][0] == pytest.approx(1.0, abs=1e-7)


def test_flywheel_map_has_rank_two():
    """The stance sees (y, vx, ω) only through (l̇, θ̇⁺) after the impact: det J = 0."""
    m = FlywheelSLIP()
    x, u = m.nominal_state()
    J = return_map_jacobian(m, x, u)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[-1] <= 1e-6 * s[0]


@pytest.mark.parametrize("make", [
    lambda: (FlywheelSLIP(FlywheelSLIPParams(r_g=0.3)), E),
    lambda: (SpokedRunner(SpokedRunnerParams(d=6)), SpokedRunner(SpokedRunnerParams(d=6))
             .rolling_energy(7.0)),
], ids=["flywheel", "spoked"])
def test_family_multiplier(make):
    """At a gait: ∇E is a left eigenvector with multiplier 1, the family tangent (gaits of
    neighbouring energies) a right one, and one stride loses energy to second order only
    (doubling the perturbation quadruples the loss)."""
    model, energy = make()
    if isinstance(model, FlywheelSLIP):
        x = find_fixed_point(model, model.matched_state(0.94, energy, 68 * DEG), [68 * DEG],
                             energy=energy).state
        u = np.array([68 * DEG])
    else:
        x = model.periodic_symmetric(energy, branch=1)
        u = np.array([1.0])
    c = family_check(model, x, u, energy)
    assert c["converged_neighbours"]
    assert c["left_eigenvector_error"] <= 1e-6
    assert c["family_tangent_error"] <= 1e-5
    for r in c["loss_ratio_2eps_over_eps"]:
        assert 3.7 <= r <= 4.3
    fp = find_fixed_point(model, x, u, energy=energy)
    assert fp.converged and fp.trivial.sum() == 1
    assert fp.multipliers[fp.trivial][0] == pytest.approx(1.0, abs=1e-6)


def test_family_without_energy_level():
    """Without ``energy=`` the shooting problem is singular along the family; the
    least-squares Newton still lands on a lossless gait of the family."""
    m = FlywheelSLIP()
    x, u = m.nominal_state()
    fp = find_fixed_point(m, x * 1.002, u)
    assert fp.converged
    assert m.stride(fp.state, u).info["impact_loss"] <= 1e-9 * m.energy(fp.state)


def test_spoked_fixed_point_turns_one_spacing():
    m = SpokedRunner(SpokedRunnerParams(d=7))
    Ev = m.rolling_energy(5.0)
    fp = find_fixed_point(m, m.periodic_symmetric(Ev, 1) * 1.001, [1.0], energy=Ev)
    assert fp.converged and fp.stable
    assert fp.multipliers.size == 3 and fp.nontrivial.size == 2
    s = m.stride(fp.state, [1.0])
    r = s.info["result"]
    assert s.info["spoke"] == 1
    assert (fp.state[0] - r.psi_td) + fp.state[2] * s.t_flight == pytest.approx(2 * math.pi / 7,
                                                                                rel=1e-9)


# --- stability maps -----------------------------------------------------------------------
def test_flywheel_map_at_zero_inertia_matches_slips():
    """The flywheel sweep at r_g = 0 finds SLIP's gaits and stability (SLIPApexSweep)."""
    from slip_envs.analysis.sweeps import SLIPApexSweep

    betas = np.radians([66.0, 67.0, 68.0, 69.0])
    a = stability_map(FlywheelApexSweep(), [0.0], betas, workers=1, progress=False)
    b = stability_map(SLIPApexSweep(), [20_000.0], betas, workers=1, progress=False)
    np.testing.assert_array_equal(a.n_fixed, b.n_fixed)
    np.testing.assert_array_equal(a.stable, b.stable)
    np.testing.assert_allclose(a.max_abs, b.max_abs, rtol=1e-5)  # FD against exact Jacobians


def test_spoked_map_cells():
    smap = stability_map(SpokedSweep(branch=1), [3.0, 7.0], [5.0], workers=1, progress=False)
    assert smap.n_fixed[0, 0] >= 1 and smap.n_fixed[1, 0] >= 1
    assert not smap.stable[0, 0] and smap.stable[1, 0]  # d = 3 unstable, d = 7 stable at 5 m/s


def test_band_edges_at_zero_inertia_are_slips():
    """The band edges of the flywheel SLIP at r_g = 0 are located at SLIP's (66.3055° fold,
    68.8536° flip, which the same solver finds on the SLIP model)."""
    fly = FlywheelSLIP(FlywheelSLIPParams(r_g=0.0))
    fold = locate_bifurcation(fly, fly.matched_state(1.05, E, 66.8 * DEG), [66.8 * DEG],
                              kind="fold", energy=E)
    flip = locate_bifurcation(fly, fly.matched_state(0.94, E, 68.5 * DEG), [68.5 * DEG],
                              kind="flip", energy=E)
    slip_fold = locate_bifurcation(SLIP(), [1.05, 5.0], [66.8 * DEG], kind="fold", energy=E)
    assert fold.converged and flip.converged
    assert math.degrees(fold.value) == pytest.approx(math.degrees(slip_fold.value), abs=1e-6)
    assert math.degrees(fold.value) == pytest.approx(SLIP_BAND_DEG[0], abs=1e-4)
    assert math.degrees(flip.value) == pytest.approx(SLIP_BAND_DEG[1], abs=1e-4)


# --- robustness ---------------------------------------------------------------------------
def test_robustness_tools_run_on_both_models():
    f = FlywheelSLIP()
    x, u = f.nominal_state()
    st = max_step_height(f, x, action=u, h_max=0.05)
    assert 0.0 < st.up < 0.05 and st.up_failure == "no_touchdown"
    assert terrain_survival(f, x, action=u, roughness=0.002, seeds=3, max_strides=20) \
        .strides.tolist() == [20, 20, 20]
    s = SpokedRunner(SpokedRunnerParams(d=7))
    Ev = s.rolling_energy(5.0)
    xs = s.periodic_symmetric(Ev, 1)
    b = basin_line(s, xs, xs[0] + np.array([-0.002, 0.0, 0.002]), "theta", action=[1.0],
                   energy=Ev, n_strides=20)
    assert b.outcome[1] in ("converged", "bounded")
    st = max_step_height(s, xs, action=[1.0], h_max=0.1)
    assert st.up > 0.0 and st.down > 0.0


# --- the study ----------------------------------------------------------------------------
def test_speed_intervals():
    grid = [1.0, 1.5, 2.0, 2.5, 3.0]
    assert speed_intervals([1.0, 1.5, 2.5], grid) == [[1.0, 1.5], [2.5, 2.5]]
    assert speed_intervals([], grid) == []


def test_quick_study_writes_figure_and_json(tmp_path):
    study = figure_spoked_study(tmp_path, quick=True)
    assert (tmp_path / "spoked_study.png").stat().st_size > 10_000
    on_disk = json.loads((tmp_path / "spoked_study.json").read_text())
    assert on_disk["slip_band_deg"] == list(SLIP_BAND_DEG)
    lo, hi = study["slip_band_reproduced_deg"]
    assert lo == pytest.approx(SLIP_BAND_DEG[0], abs=1e-4)
    assert hi == pytest.approx(SLIP_BAND_DEG[1], abs=1e-4)
    rows = {r["r_g_over_l0"]: r for r in study["flywheel"]["rows"]}
    # inertia moves the band towards steeper legs
    assert rows[0.2]["band_deg"][0] > rows[0.0]["band_deg"][0]
    assert rows[0.2]["band_deg"][1] > rows[0.0]["band_deg"][1]
    assert rows[0.2]["low"]["kind"] == "fold" and rows[0.2]["high"]["kind"] == "flip"
    fast = {q["d"]: q for q in study["spoked"]["branches"]["fast"]["per_d"]}
    assert fast[6]["stable_speeds"] and not fast[3]["stable_speeds"]
    for c in study["family_checks"]:
        assert c["left_eigenvector_error"] <= 1e-6


def test_cli_help_and_quick_run(tmp_path, capsys):
    from slip_envs.analysis.__main__ import main

    with pytest.raises(SystemExit):
        main(["spoked-study", "--help"])
    out = capsys.readouterr().out
    assert "--rg-max" in out and "default 0.5" in out and "--d-range" in out
    assert main(["spoked-study", "--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    assert (tmp_path / "spoked_study.json").exists()
    with pytest.raises(SystemExit):
        main(["spoked-study", "--beta-range", "70", "60", "--out", str(tmp_path)])
