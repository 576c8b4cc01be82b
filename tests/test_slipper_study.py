"""The SLIPPER study (analysis/slipper_study.py) against the source's saved results.

The source (walkerModels, SLIPPER/result/SLIPPER_PControl/*.mat; their numbers are in
analysis/_slipper_source_data.py, checked below against a fresh extraction when the
mirror is present) reports, at beta = 66 deg, g~ = 0.2, gain 2, on the touchdown section of
the hip's velocity, duty factors, running frequencies and reduced-section max |lambda| of
its accepted grid points. For k~ from 7.5 to 9.2, where its optimizer converged tightly:

* our model run from the source's own saved points (delta, phi, phi_dot, phi_dot_des)
  reproduces its duty factor and frequency to 2e-3 and its max |lambda| to 5e-3;
* the study's exact gaits (phi_dot_des solved, speed exactly 1) reproduce them to the same
  tolerances (the source's accepted band interpolated at delta*; where delta* lies outside
  the band, the band's best point), e.g. k~ = 7.533: duty 0.514, f 0.609, max |lambda| 0.777.
"""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from slip_envs.analysis.linearize import return_map_jacobian
from slip_envs.analysis.slipper_study import (figure_slipper_bands, run_study, source_points,
                                              table)
from slip_envs.models.slipper import SLIPPERParams, SLIPPERTouchdown

ROOT = Path(__file__).resolve().parents[1]
MIRROR = Path("/work/.mirror/KennethChao+walkerModels/repo")
BETA_DEG, G_TILDE = 66.0, 0.2
K_LO, K_HI = 7.5, 9.2  #: where the source's optimizer converged tightly [-]
DUTY_TOL = FREQ_TOL = 2e-3
LAMBDA_TOL = 5e-3


def _source_in_range():
    pts = source_points(BETA_DEG, G_TILDE)
    return [q for q in pts if q["stable"] and K_LO <= q["k_tilde"] <= K_HI]


def test_our_model_reproduces_the_sources_saved_points():
    pts = _source_in_range()
    assert len(pts) >= 15
    beta = math.radians(BETA_DEG)
    for q in pts:
        p = SLIPPERParams.source(k_tilde=q["k_tilde"], g_tilde=G_TILDE, hip_mode="p",
                                 pitch_rate_action=True)
        red = SLIPPERTouchdown(p, speed=1.0, velocity="hip")
        x = np.array([q["delta"], q["phi"], q["phi_dot"]])
        u = np.array([beta, q["phi_dot_des"]])
        s = red.stride(x, u)
        assert s.ok
        assert s.duty_factor == pytest.approx(q["duty_factor"], abs=DUTY_TOL)
        assert 1.0 / s.period == pytest.approx(q["frequency"], abs=FREQ_TOL)
        lam = np.max(np.abs(np.linalg.eigvals(return_map_jacobian(red, x, u))))
        assert lam == pytest.approx(q["max_abs"], abs=LAMBDA_TOL)


def test_the_studys_exact_gaits_reproduce_the_source():
    ks = sorted({q["k_tilde"] for q in _source_in_range()})
    study = run_study(ks, beta_deg=BETA_DEG, g_tilde=G_TILDE, sections=("hip",))
    seen = {}
    for row in study["rows"]:
        (g,) = row["hip"]["slipper_p"]
        assert g["residual_full"] <= 1e-10 and g["state_full"][0] == 1.0
        src = g["source"]
        ref = src["at_delta"] or src["best"]
        assert g["duty_factor"] == pytest.approx(ref["duty_factor"], abs=DUTY_TOL)
        assert g["frequency"] == pytest.approx(ref["frequency"], abs=FREQ_TOL)
        assert g["reduced"]["max_abs"] == pytest.approx(ref["max_abs"], abs=LAMBDA_TOL)
        # the source's verdict (reduced: stable) and the full section's (unstable)
        assert g["reduced"]["stable"] and not g["full"]["stable"]
        seen[round(row["k_tilde"], 3)] = g
    for k, duty, freq, lam in ((7.533, 0.514, 0.609, 0.777), (9.133, 0.358, 0.416, 0.681)):
        g = seen[k]
        assert g["duty_factor"] == pytest.approx(duty, abs=DUTY_TOL)
        assert g["frequency"] == pytest.approx(freq, abs=FREQ_TOL)
        assert g["reduced"]["max_abs"] == pytest.approx(lam, abs=LAMBDA_TOL)


def test_passive_gaits_are_gaits_and_slip_sections_agree():
    study = run_study([8.0])
    row = study["rows"][0]
    (slip,) = row["slip"]
    assert slip["full"]["max_abs"] == pytest.approx(slip["reduced"]["max_abs"])
    for sec in ("hip", "com"):
        assert row[sec]["slipper_passive"]
        for g in row[sec]["slipper_passive"]:  # energy brings the speed back to 1
            assert g["residual_full"] <= 1e-10 and g["speed_mismatch"] <= 1e-10
            assert sum(g["full"]["trivial"]) == 1
        (gp,) = row[sec]["slipper_p"]
        assert gp["duty_factor"] > 0.25
        assert gp["reduced"]["max_abs"] < 1.0 < gp["full"]["max_abs"]
    text = table(study)
    assert "nan" not in text and "k~ [-]" in text and "f [v/l0]" in text


@pytest.mark.skipif(not MIRROR.exists(), reason="the source's repository is not mirrored here")
def test_embedded_source_numbers_match_the_mat_files():
    spec = importlib.util.spec_from_file_location("extract_slipper_source",
                                                  ROOT / "tools" / "extract_slipper_source.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["extract_slipper_source"] = mod
    spec.loader.exec_module(mod)
    text = mod.render(mod.extract(MIRROR))
    assert text == (ROOT / "analysis" / "_slipper_source_data.py").read_text()


def test_cli_writes_its_files_and_shows_defaults(tmp_path, capsys):
    from slip_envs.analysis.__main__ import main

    assert main(["slipper-study", "--out", str(tmp_path), "--k-range", "8", "9",
                 "--n-k", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "delta* [rad]" in out
    assert json.loads((tmp_path / "slipper_study.json").read_text())["config"]["sections"] \
        == ["hip", "com"]
    assert (tmp_path / "slipper_study.png").stat().st_size > 0
    with pytest.raises(SystemExit):
        main(["slipper-study", "--help"])
    assert "(default: 16)" in capsys.readouterr().out


def test_quick_figure_of_the_bands(tmp_path):
    data = figure_slipper_bands(tmp_path, quick=True)
    assert (tmp_path / "slipper_bands.png").stat().st_size > 10_000
    on_disk = json.loads((tmp_path / "slipper_bands.json").read_text())
    assert on_disk["configurations"][0]["beta_deg"] == data["configurations"][0]["beta_deg"]
    confs = data["configurations"]
    assert [c["beta_deg"] for c in confs[:5]] == [66.0, 68.0, 70.0, 72.0, 74.0]
    assert [c["g_tilde"] for c in confs[5:]] == [0.12, 0.2, 0.28, 0.36, 0.44]
    with_source = 0
    for c in confs:
        assert c["source_points"] and c["gaits"]
        for g in c["gaits"]:
            assert g["duty_factor"] > 0.25
            if g["source"]:
                with_source += 1
                ref = g["source"]["at_delta"] or g["source"]["best"]
                assert g["max_abs_reduced"] == pytest.approx(ref["max_abs"], abs=0.05)
    assert with_source >= 10
