"""CLI: help, clear errors, and JSON + PNG from every subcommand (tiny sizes)."""
from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import slip_envs.analysis.__main__ as cli

ROOT = Path(__file__).resolve().parents[1]


def run(argv):
    return cli.main([str(a) for a in argv])


def test_help_in_a_subprocess_lists_every_subcommand():
    r = subprocess.run([sys.executable, "-m", "slip_envs.analysis", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for name in ("fixed-points", "stability-map", "robustness", "bifurcation", "figures"):
        assert name in r.stdout
    if importlib.util.find_spec("slip_envs.analysis.hopper_maps") is not None:
        assert "hopper-region" in r.stdout  # added by slip_envs.analysis.hopper_maps.register_cli


@pytest.mark.parametrize("command", ["fixed-points", "stability-map", "robustness",
                                     "bifurcation", "figures"])
def test_subcommand_help_documents_every_option(command, capsys):
    with pytest.raises(SystemExit) as e:
        run([command, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    parser = cli.build_parser()
    sub = parser._subparsers._group_actions[0].choices[command]
    for action in sub._actions:
        if action.option_strings and action.dest != "help":
            assert action.help, f"{command} {action.option_strings} has no help"
            assert action.option_strings[0] in out
    # every default is shown
    assert "(default:" in out
    for action in sub._actions:
        if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
            assert f"(default: {action.default}" in " ".join(out.split()), (
                command, action.option_strings)


@pytest.mark.parametrize("argv, message", [
    (["fixed-points", "--beta", "200"], "touchdown angle must be in (0, 180)"),
    (["fixed-points", "--n-starts", "0"], "integer >= 1"),
    (["fixed-points", "--m", "-80"], "must be finite and > 0"),
    (["fixed-points", "--energy", "10"], "below the touchdown height"),
    (["stability-map", "--beta-range", "80", "50"], "LO < HI"),
    (["stability-map", "--k-range", "abc", "5"], "must be a number"),
    (["robustness", "--beta", "40"], "no periodic gait"),
    (["robustness", "--roughness", "-1"], ">= 0"),
    (["no-such-command"], "invalid choice"),
    (["bifurcation", "--parameter", "mass"], "--parameter for --section apex must be one of"),
    (["bifurcation", "--range", "70", "75"], "outside --range"),
    (["bifurcation", "--range", "75", "70"], "LO < HI"),
    (["bifurcation", "--max-points", "1"], "integer >= 2"),
    (["bifurcation", "--section", "touchdown", "--parameter", "energy"], "must be one of"),
    (["figures", "--only", "nope"], "unknown figure"),
])
def test_bad_options_error_clearly(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        run(argv + (["--out", tmp_path] if argv[0] != "no-such-command" else []))
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_fixed_points_writes_json_and_png(tmp_path, capsys):
    assert run(["fixed-points", "--beta", "68", "--n-starts", "12", "--out", tmp_path]) == 0
    data = json.loads((tmp_path / "fixed_points.json").read_text())
    fps = data["fixed_points"]
    assert len(fps) == 2 and sum(f["stable"] for f in fps) == 1
    for png in ("return_map.png", "multipliers.png"):
        assert (tmp_path / png).stat().st_size > 1000
    out = capsys.readouterr().out
    assert "2 fixed point(s)" in out and "max|lambda|" in out
    assert run(["fixed-points", "--section", "touchdown", "--n-starts", "8",
                "--out", tmp_path / "td"]) == 0
    assert json.loads((tmp_path / "td" / "fixed_points.json").read_text())["fixed_points"]


def test_stability_map_writes_files(tmp_path, capsys):
    assert run(["stability-map", "--n-k", "3", "--n-beta", "4", "--k-range", "15000", "25000",
                "--beta-range", "64", "70", "--workers", "1", "--no-progress",
                "--out", tmp_path]) == 0
    data = json.loads((tmp_path / "stability_map.json").read_text())
    assert data["summary"]["cells"] == 12
    assert (tmp_path / "stability_map.npz").exists()
    assert (tmp_path / "stability_map.png").stat().st_size > 1000
    assert "with gait" in capsys.readouterr().out
    assert run(["stability-map", "--sweep", "touchdown", "--n-k", "2", "--n-beta", "3",
                "--beta-range", "60", "70", "--workers", "1", "--no-progress",
                "--out", tmp_path / "td"]) == 0
    assert (tmp_path / "td" / "stability_map.png").exists()


def test_robustness_writes_files(tmp_path, capsys):
    assert run(["robustness", "--basin-n", "8", "--seeds", "3", "--max-strides", "20",
                "--out", tmp_path]) == 0
    data = json.loads((tmp_path / "robustness.json").read_text())
    assert data["fixed_point"]["stable"]
    assert len(data["terrain"]["strides"]) == 3
    assert data["max_step"]["up"] > 0
    assert (tmp_path / "robustness.png").stat().st_size > 1000
    assert "step up" in capsys.readouterr().out


def test_extension_modules(monkeypatch):
    # a module that does not exist (yet) is skipped ...
    monkeypatch.setattr(cli, "EXTENSIONS", ("slip_envs.analysis._no_such_module_xyz",))
    cli.build_parser()
    # ... but a broken import inside an existing one is not hidden
    real = cli.importlib.import_module

    def fake(name, *a, **k):
        if name == "slip_envs.analysis._broken_ext":
            raise ModuleNotFoundError("No module named 'missing_dep'", name="missing_dep")
        return real(name, *a, **k)
    monkeypatch.setattr(cli.importlib, "import_module", fake)
    monkeypatch.setattr(cli, "EXTENSIONS", ("slip_envs.analysis._broken_ext",))
    with pytest.raises(ModuleNotFoundError):
        cli.build_parser()


def test_plot_helpers_write_pngs(tmp_path):
    import numpy as np

    from slip_envs.analysis import plots

    figs = [
        plots.plot_multipliers([0.5 + 0.2j, 0.5 - 0.2j, 1.0], [False, False, True],
                               path=tmp_path / "m.png"),
        plots.plot_return_map(np.linspace(0, 1, 20), np.linspace(0, 1, 20) ** 2,
                              cobweb_start=0.9, cobweb_map=lambda x: x * x, fixed_points=[0, 1],
                              stable=[True, False], path=tmp_path / "r.png"),
        plots.plot_phase_portrait([np.random.default_rng(0).standard_normal((10, 2))],
                                  path=tmp_path / "p.png"),
        plots.plot_basin(np.arange(3), np.arange(4), np.ones((3, 4), bool), fixed_point=(1, 1),
                         path=tmp_path / "b.png"),
        plots.plot_stability_region(np.arange(3), np.arange(4), np.full((3, 4), 0.5),
                                    np.eye(3, 4, dtype=bool), np.ones((3, 4), bool),
                                    path=tmp_path / "s.png"),
    ]
    for f in figs:
        plots.close(f)
    for name in "mrpbs":
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


@pytest.mark.parametrize("argv", [
    ["fixed-points", "--n-starts", "4"],
    ["stability-map", "--n-k", "1", "--n-beta", "1", "--workers", "1", "--no-progress"],
    ["robustness", "--basin-n", "2", "--seeds", "1", "--max-strides", "2"],
    ["hopper-region", "--n", "3"],
    ["slipper-study", "--n-k", "1", "--k-range", "8", "9"],
])
def test_out_that_is_a_file_errors_clearly(argv, capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    if argv[0] in ("hopper-region", "slipper-study") and importlib.util.find_spec(
            f"slip_envs.analysis.{'hopper_maps' if argv[0] == 'hopper-region' else 'slipper_study'}") is None:
        pytest.skip("extension module not present")
    with pytest.raises(SystemExit) as e:
        run(argv + ["--out", blocker])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--out" in err and "a_file" in err


@pytest.mark.parametrize("argv, message", [
    (["--beta", "200"], "touchdown angle must be in (0, 180)"),
    (["--n-k", "0"], "integer >= 1"),
    (["--g-tilde", "nan"], "must be finite and > 0"),
    (["--k-range", "7", "inf"], "must be finite and > 0"),
    (["--gain", "-1"], ">= 0"),
    (["--duty-min", "2"], "in [0, 1)"),
])
def test_slipper_study_bad_options_error_clearly(argv, message, capsys, tmp_path):
    if importlib.util.find_spec("slip_envs.analysis.slipper_study") is None:
        pytest.skip("slip_envs.analysis.slipper_study not present")
    with pytest.raises(SystemExit) as e:
        run(["slipper-study", *argv, "--out", tmp_path])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_bifurcation_writes_diagram_and_finds_the_edges(tmp_path, capsys):
    assert run(["bifurcation", "--range", "65", "70", "--max-points", "80", "--no-progress",
                "--out", tmp_path]) == 0
    data = json.loads((tmp_path / "bifurcation.json").read_text())
    assert data["parameter"] == "beta" and data["unit_shown"] == "deg"
    kinds = {b["kind"]: b["value"] for br in data["branches"] for b in br["bifurcations"]}
    import math

    assert math.degrees(kinds["fold"]) == pytest.approx(66.3055, abs=1e-4)
    assert math.degrees(kinds["flip"]) == pytest.approx(68.8536, abs=1e-4)
    assert any(br["children"] for br in data["branches"])  # the period-2 branch
    assert (tmp_path / "bifurcation.png").stat().st_size > 5000
    out = capsys.readouterr().out
    assert "fold" in out and "flip" in out
    # the source's system in k~, through the fold at g~ = 0.46, beta = 72 deg
    assert run(["continuation", "--section", "touchdown", "--parameter", "k_tilde", "--beta", "72",
                "--range", "16", "19", "--no-switch", "--no-progress",
                "--out", tmp_path / "td"]) == 0
    data = json.loads((tmp_path / "td" / "bifurcation.json").read_text())
    assert len(data["branches"]) == 1  # the stable and unstable gaits are one branch
    folds = [b["value"] for b in data["branches"][0]["bifurcations"] if b["kind"] == "fold"]
    assert folds and folds[0] == pytest.approx(17.9084, abs=1e-3)
