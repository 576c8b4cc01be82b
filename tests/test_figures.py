"""The figures command: registry, missing builders, quick figures, the source comparison."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import slip_envs
import slip_envs.analysis.__main__ as cli
from slip_envs.analysis import figures
from slip_envs.analysis.figures import (REGISTRY, SOURCE_BETA_FILE, SOURCE_DELTA_TOL, SOURCE_G_FILE,
                                        SOURCE_LAMBDA_RTOL, MissingBuilder, build_figures,
                                        compare_with_source, load_builder, load_source_mat,
                                        source_fixed_points)

OWN = ("slip_source_branches", "seyfarth_region", "rollouts")
OTHERS = ("hopper_regions", "cham_hopper", "slipper_bands")

source_available = pytest.mark.skipif(load_source_mat(SOURCE_BETA_FILE) is None,
                                      reason="the source's repository is not checked out here")


def test_registry_names_every_builder():
    assert set(OWN) | set(OTHERS) <= set(REGISTRY)
    assert REGISTRY["hopper_regions"] == "slip_envs.analysis.hopper_maps:figure_hopper_regions"
    assert REGISTRY["cham_hopper"] == "slip_envs.analysis.hopper_maps:figure_cham_hopper"
    assert REGISTRY["slipper_bands"] == "slip_envs.analysis.slipper_study:figure_slipper_bands"
    for name in OWN:
        assert callable(load_builder(name))
    with pytest.raises(ValueError, match="unknown figure"):
        load_builder("no_such_figure")


def test_missing_builder_is_a_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(REGISTRY, "ghost", "slip_envs.analysis._no_such_module:figure_ghost")
    monkeypatch.setitem(REGISTRY, "ghost2", "slip_envs.analysis.figures:figure_ghost2")
    with pytest.raises(MissingBuilder, match="ghost.*missing"):
        load_builder("ghost")
    with pytest.raises(MissingBuilder, match="has no function figure_ghost2"):
        load_builder("ghost2")
    assert cli.main(["figures", "--out", str(tmp_path), "--only", "ghost", "ghost2"]) == 1
    err = capsys.readouterr().err
    assert "figure 'ghost'" in err and "figure 'ghost2'" in err
    assert "2 figure(s) could not be drawn" in err
    report = json.loads((tmp_path / "figures.json").read_text())
    assert "error" in report["ghost"]


def test_unknown_figure_name_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["figures", "--out", str(tmp_path), "--only", "nope"])
    assert e.value.code == 2
    assert "unknown figure" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown figure"):
        build_figures(tmp_path, ["nope"])


def _check_png(path, min_bytes=5000):
    from PIL import Image

    assert path.stat().st_size > min_bytes
    with Image.open(path) as im:
        assert im.size[0] > 200 and im.size[1] > 200


@pytest.fixture(scope="module")
def quick_figures(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    report = build_figures(out, list(OWN), quick=True, echo=None)
    return out, report


def test_quick_figures_write_png_and_json(quick_figures):
    out, report = quick_figures
    for name in OWN:
        assert "error" not in report[name]
        _check_png(out / f"{name}.png")
        data = json.loads((out / f"{name}.json").read_text())
        assert data


def test_rollouts_gif_per_env(quick_figures):
    from PIL import Image

    out, _ = quick_figures
    data = json.loads((out / "rollouts.json").read_text())
    assert set(data["envs"]) == set(slip_envs.ENV_IDS)
    for env_id, entry in data["envs"].items():
        with Image.open(entry["gif"]) as im:
            assert im.format == "GIF" and getattr(im, "n_frames", 1) == entry["frames"]
            assert entry["frames"] >= 2
        # the controller keeps each env on its gait for the whole (quick) rollout
        assert entry["failure"] is None, env_id
        assert entry["closed_loop_radius"] <= 1.0 + 1e-6


def test_seyfarth_region_edges_bound_the_stable_cells(quick_figures):
    out, _ = quick_figures
    data = json.loads((out / "seyfarth_region.json").read_text())
    edges = [e for e in data["edges"] if e["fold"] is not None and e["flip"] is not None]
    assert edges
    ks = np.array(data["map"]["k"])
    betas = np.array(data["map"]["beta"])
    stable = np.array(data["map"]["stable"])
    for e in edges:
        assert e["fold"] < e["flip"]  # fold on the low-beta side, flip on the high side
        i = int(np.argmin(np.abs(ks - e["k"])))
        if abs(ks[i] - e["k"]) < 1e-6 * e["k"]:
            inside = stable[i][(betas > e["fold"]) & (betas < e["flip"])]
            outside = stable[i][(betas < e["fold"] - 1e-3) | (betas > e["flip"] + 1e-3)]
            assert not outside.any()
            assert inside.all()
    # Seyfarth's runner: at 20 kN/m the band is 66.3055 .. 68.8536 deg
    k20 = [e for e in edges if abs(e["k"] - 20_000.0) < 1.0]
    for e in k20:
        assert math.degrees(e["fold"]) == pytest.approx(66.3055, abs=1e-4)
        assert math.degrees(e["flip"]) == pytest.approx(68.8536, abs=1e-4)


@source_available
def test_source_fixed_points_agree_where_the_source_converged():
    for path in (SOURCE_BETA_FILE, SOURCE_G_FILE):
        table = source_fixed_points(load_source_mat(path))
        entry = next(e for e in table if abs(e["g_tilde"] - 0.46) < 1e-9
                     and abs(math.degrees(e["beta"]) - 72.0) < 1e-6)
        rows = compare_with_source(entry["points"], entry["beta"], entry["g_tilde"])
        good = [r for r in rows if r["source_converged"]]
        assert len(good) >= 40
        for r in good:
            assert r["project_converged"]
            assert abs(r["project_delta"] - r["delta"]) <= SOURCE_DELTA_TOL
        comparable = [r for r in rows if r["multiplier_comparable"]]
        assert len(comparable) >= 40
        for r in comparable:
            assert r["multiplier_agrees"], r
            assert r["stability_agrees"], r
            assert r["multiplier_error"] <= SOURCE_LAMBDA_RTOL * max(1.0, abs(r["multiplier"]))
        # what the source did not converge on: its points past the fold (k~ = 17.94 > 17.908)
        # are not gaits of the project's map
        past = [r for r in rows if r["k_tilde"] > 17.91]
        assert past and all(not r["source_converged"] and not r["project_converged"]
                            for r in past)


@source_available
def test_quick_source_figure_json_has_both_sides(quick_figures):
    out, _ = quick_figures
    data = json.loads((out / "slip_source_branches.json").read_text())
    assert data["source_available"]
    entry = data["beta_sweep"][0]
    assert entry["branches"] and entry["source"]
    agg = entry["source_agreement"]
    assert agg["delta_agrees"] == agg["source_converged"] > 0
    assert agg["multiplier_agrees"] == agg["multiplier_comparable"] > 0
    kinds = {b["kind"] for br in entry["branches"] for b in br["bifurcations"]}
    assert {"fold", "flip"} <= kinds


def test_missing_source_repository_is_reported(monkeypatch, tmp_path):
    monkeypatch.setenv("SLIP_ENVS_SOURCE_REPO", str(tmp_path / "nowhere"))
    assert load_source_mat(SOURCE_BETA_FILE) is None
    assert figures.source_repo() == tmp_path / "nowhere"
