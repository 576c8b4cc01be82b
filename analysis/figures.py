"""The project's figures: ``python -m slip_envs.analysis figures --out DIR [--only NAME ...]``.

Each figure is built by a function ``figure_<name>(out: pathlib.Path, *, quick: bool = False)
-> dict`` that writes ``out/<name>.png`` (and ``out/<name>.gif`` for animations) and
``out/<name>.json`` with the numbers behind it, and returns the JSON dict. Where the
source (the notes' MATLAB code, walkerModels) saved numbers, they are put beside the
project's in the JSON and drawn as markers. :data:`REGISTRY` maps each name to its builder
as ``"module:function"``; builders of other modules are imported only when drawn, so a
missing one is a clear error (:class:`MissingBuilder`), not an import failure.

This module's builders:

* ``slip_source_branches`` — SLIP in the source's dimensionless system (touchdown section,
  m = l0 = 1, touchdown speed 1; :func:`slip_envs.analysis.dimensionless.source_si_params`):
  the touchdown velocity angle delta* and the nontrivial multiplier of every periodic
  gait against k~, at g~ = 0.46 for beta = 66, 68, 70, 72, 74 deg, and at beta = 72 deg
  for g~ = 0.21 ... 1.51 (the source's comparison with the literature), both branches
  traced by continuation; the source's saved fixed points (result/Comparison2Paper/*.mat)
  as markers, and each compared with the project's fixed point at the same k~.
* ``seyfarth_region`` — the J-shaped stable region of SLIP (Seyfarth et al. 2002) in the
  (beta, k) plane at the energy of a 1 m apex at 5 m/s, on a stability map, with its
  edges — the fold (lower beta) and the flip (upper beta) — located by continuation.
* ``rollouts`` — one animated GIF per registered env (``slip_envs.ENV_IDS``) from the env's
  own ``render()``, under a fixed seed, from the periodic gait nearest the env's start and
  a small local controller (LQR on the stride map's linearization where it stabilises,
  else the held action).
"""
from __future__ import annotations

import importlib
import io
import json
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from slip_envs.analysis._cli import write_json

#: figure name -> "module:function" of its builder
REGISTRY: dict[str, str] = {
    "slip_source_branches": "slip_envs.analysis.figures:figure_slip_source_branches",
    "seyfarth_region": "slip_envs.analysis.figures:figure_seyfarth_region",
    "rollouts": "slip_envs.analysis.figures:figure_rollouts",
    "hopper_regions": "slip_envs.analysis.hopper_maps:figure_hopper_regions",
    "cham_hopper": "slip_envs.analysis.hopper_maps:figure_cham_hopper",
    "slipper_bands": "slip_envs.analysis.slipper_study:figure_slipper_bands",
}

#: where the source's git repository (walkerModels) is checked out; override with the
#: environment variable SLIP_ENVS_SOURCE_REPO
SOURCE_REPO_DEFAULT = "/work/.mirror/KennethChao+walkerModels/repo"
SOURCE_BETA_FILE = "SLIP/result/Comparison2Paper/fixedPointData_Varing_beta_082118_2247.mat"
SOURCE_G_FILE = "SLIP/result/Comparison2Paper/fixedPointData_Varing_g_082118_2222.mat"
SOURCE_BETAS_DEG = (66.0, 68.0, 70.0, 72.0, 74.0)  #: the source's beta sweep at g~ = 0.46
SOURCE_G_TILDES = (0.21, 0.46, 0.66, 0.86, 1.11, 1.31, 1.51)  #: its g~ sweep at 72 deg
SOURCE_G_TILDE = 0.46  #: g~ of the beta sweep
SOURCE_BETA_DEG = 72.0  #: beta of the g~ sweep [deg]
SOURCE_K_RANGE = (1.0, 30.0)  #: the source's k~ range
DELTA_MAX = 1.45  #: largest touchdown velocity angle scanned for starting gaits [rad]
SCAN_STARTS = 200  #: delta starts of the scan for starting gaits
#: the source's fixed points hold to its solver's tolerance (fminunc on the squared
#: residual, accepted below 1e-6, ode45 at RelTol 1e-8): agreement within these
SOURCE_DELTA_TOL = 2e-3  #: [rad]
SOURCE_LAMBDA_RTOL = 2e-2  #: relative, on the multiplier (central difference, 1e-4 step)
SOURCE_FD_STEP = 1e-4  #: the source's perturbation of delta for its multiplier [rad]
SOURCE_RESIDUAL_TOL = 1e-4  #: |P(delta) - delta| [rad] below which a source point is a gait
#: the source's multipliers are compared only away from grazing touchdown (delta* at least
#: this [rad]; closer, its stance integration at RelTol 1e-8 decides a near-zero liftoff
#: speed, and its failure sentinel (state x 1e3) enters the central difference) ...
SOURCE_GRAZING_MARGIN = 0.03
#: ... and below this modulus (larger ones are that sentinel or dominated by its
#: integration error) [-]
SOURCE_LAMBDA_MAX = 100.0
ROLLOUT_SEED = 0  #: seed of every rollout
ROLLOUT_STEPS = 24  #: strides per rollout GIF (quick: QUICK_ROLLOUT_STEPS)
QUICK_ROLLOUT_STEPS = 3
#: a rollout starts this fraction of the way from the gait to the env's reset state, so
#: that the controller's pull back to the gait shows
ROLLOUT_PERTURBATION = 0.3
ROLLOUT_FPS = 4  #: frames per second of the GIFs
SEYFARTH_E_APEX = 1.0  #: apex height defining Seyfarth's energy [m]
SEYFARTH_SPEED = 5.0  #: apex speed defining it [m/s]
SEYFARTH_K_RANGE = (5_000.0, 40_000.0)  #: leg stiffness range [N/m]
SEYFARTH_K_REF = 20_000.0  #: Seyfarth's runner [N/m], always among the edges
SEYFARTH_BETA_RANGE_DEG = (50.0, 80.0)  #: touchdown angle range [deg]


class MissingBuilder(LookupError):
    """A registered figure whose builder cannot be imported here."""


def load_builder(name: str) -> Callable[..., dict[str, Any]]:
    """The builder of figure ``name`` (ValueError if unknown, MissingBuilder if absent)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown figure {name!r}; expected one of {sorted(REGISTRY)}")
    target = REGISTRY[name]
    module, _, func = target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise MissingBuilder(f"figure {name!r}: its builder {target} is missing (module "
                             f"{exc.name} is not installed on this branch)") from exc
    fn = getattr(mod, func, None)
    if not callable(fn):
        raise MissingBuilder(f"figure {name!r}: its builder {target} is missing ({module} "
                             f"has no function {func})")
    return fn


def build_figures(out: str | Path, names: Sequence[str] | None = None, *, quick: bool = False,
                  echo: Callable[[str], None] | None = print,
                  progress: bool = False) -> dict[str, dict[str, Any]]:
    """Draw the named figures (default: all) into ``out``. Returns name -> {"seconds",
    "files"} or {"error"} per figure; unknown names raise ValueError before anything runs.
    ``echo`` reports each figure; ``progress`` adds a bar counting figures."""
    out = Path(out)
    names = list(REGISTRY) if not names else list(dict.fromkeys(names))
    for n in names:
        if n not in REGISTRY:
            raise ValueError(f"unknown figure {n!r}; expected one of {sorted(REGISTRY)}")
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, dict[str, Any]] = {}
    bar = None
    if progress:
        from slip_envs._extras import progress_bar

        bar = progress_bar(len(names), "figures", "figure")
    try:
        for n in names:
            _build_one(n, out, quick, echo, report)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return report


def _build_one(n: str, out: Path, quick: bool, echo: Callable[[str], None] | None,
               report: dict[str, dict[str, Any]]) -> None:
    try:
        fn = load_builder(n)
    except MissingBuilder as exc:
        report[n] = {"error": str(exc)}
        if echo:
            echo(f"error: {exc}")
        return
    t0 = time.perf_counter()
    fn(out, quick=quick)
    dt = time.perf_counter() - t0
    files = sorted(str(p) for p in [*out.glob(f"{n}.*"), *out.glob(f"{n}_*")])
    report[n] = {"seconds": dt, "files": files}
    if echo:
        echo(f"{n}: {dt:.1f} s -> {', '.join(files)}")


# --- shared drawing -------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path, name: str, data: dict[str, Any]) -> dict[str, Any]:
    from slip_envs.analysis.plots import DPI

    fig.savefig(out / f"{name}.png", dpi=DPI, bbox_inches="tight")
    _pyplot().close(fig)
    write_json(out / f"{name}.json", data)
    return json.loads((out / f"{name}.json").read_text())


# --- the source's saved fixed points ---------------------------------------------------------
def source_repo() -> Path:
    """The checkout of the source's repository (SLIP_ENVS_SOURCE_REPO or the default)."""
    return Path(os.environ.get("SLIP_ENVS_SOURCE_REPO", SOURCE_REPO_DEFAULT))


def load_source_mat(path: str) -> dict[str, Any] | None:
    """A .mat file of the source's repository (a bare git repo or a work tree), or None
    if the repository is not available here."""
    repo = source_repo()
    data = None
    if (repo / path).is_file():
        data = (repo / path).read_bytes()
    elif repo.is_dir():
        try:
            data = subprocess.run(["git", "-C", str(repo), "show", f"HEAD:{path}"],
                                  check=True, capture_output=True, timeout=60).stdout
        except (OSError, subprocess.SubprocessError):
            data = None
    if not data:
        return None
    import scipy.io

    return scipy.io.loadmat(io.BytesIO(data))


def source_fixed_points(mat: dict[str, Any]) -> list[dict[str, Any]]:
    """The source's fixed points of one saved sweep: one entry per swept (g~, beta) with
    lists of (k~, delta*, multiplier, stable), duplicates of the 6 starts merged."""
    opt = mat["optParms"][0, 0]
    res = mat["result"][0, 0]
    ks = np.asarray(opt["kVec"], dtype=float).ravel()
    gs = np.asarray(opt["g"], dtype=float).ravel()
    betas = np.asarray(opt["beta"], dtype=float).ravel()
    out = []
    for v in range(gs.size):
        pts = []
        for key, lam_key, stable in (("stableSolution", "stableData", True),
                                     ("unstableSolution", "unstableData", False)):
            sol = np.asarray(res[key], dtype=float)[:, :, v]
            lam = np.asarray(res[lam_key], dtype=float)[:, :, v]
            for i, k in enumerate(ks):
                seen: list[float] = []
                for d, mu in zip(sol[:, i], lam[:, i]):
                    if np.isfinite(d) and not any(abs(d - q) < SOURCE_DELTA_TOL for q in seen):
                        seen.append(float(d))
                        pts.append({"k_tilde": float(k), "delta": float(d),
                                    "multiplier": float(mu), "stable": stable})
        out.append({"g_tilde": float(gs[v]), "beta": float(betas[v]), "points": pts})
    return out


# --- SLIP branches in the source's system ---------------------------------------------------------
def _touchdown(k_tilde: float, g_tilde: float):
    from slip_envs.analysis.dimensionless import source_si_params
    from slip_envs.models.slip import SLIPTouchdown

    return SLIPTouchdown(source_si_params(k_tilde, g_tilde), speed=1.0)


def source_branches(beta: float, g_tilde: float, k_range: tuple[float, float] = SOURCE_K_RANGE,
                    n_seeds: int = 8, quick: bool = False) -> list[Any]:
    """Every branch of periodic gaits of the source's SLIP against k~ at (beta [rad], g~):
    seeds from dense delta scans at ``n_seeds`` values of k~, each continued both ways
    unless an earlier branch already passes through it."""
    from slip_envs.analysis.continuation import continue_branch, on_branches
    from slip_envs.analysis.fixed_points import find_fixed_point
    from slip_envs.analysis.sweeps import SLIPTouchdownSweep, solve_cell

    branches: list[Any] = []
    spec = SLIPTouchdownSweep(g_tilde=g_tilde, delta_max=DELTA_MAX,
                              n_scan=SCAN_STARTS // (4 if quick else 1))
    for k in np.linspace(k_range[0], k_range[1], n_seeds + 2)[1:-1]:
        for fp in solve_cell(spec, float(k), beta):
            if on_branches(branches, k, fp.state, solve=lambda x, k=k: find_fixed_point(
                    _touchdown(k, g_tilde), x, [beta]).state):
                continue
            try:
                br = continue_branch(_touchdown(k, g_tilde), fp.state, "k", action=[beta],
                                     bounds=k_range, direction="both", switch=False,
                                     max_step=0.1 if quick else 0.05,
                                     max_points=120 if quick else 300)
            except ValueError:
                continue
            branches.append(br)
    return branches


def _branch_json(br: Any) -> dict[str, Any]:
    return {"parameter": br.parameter, "period": br.period, "stop_reason": br.stop_reason,
            "values": br.values.tolist(), "states": br.states.tolist(),
            "multiplier": [[float(p.nontrivial[0].real), float(p.nontrivial[0].imag)]
                           if p.nontrivial.size else None for p in br.points],
            "stable": br.stable.tolist(),
            "bifurcations": [{"kind": b.kind, "value": float(b.value),
                              "state": b.point.state.tolist(), "accuracy": float(b.accuracy)}
                             for b in br.bifurcations]}


def compare_with_source(points: Sequence[dict[str, Any]], beta: float, g_tilde: float
                        ) -> list[dict[str, Any]]:
    """Each of the source's fixed points (k~, delta*, multiplier) beside the project's.

    For each: ``residual_at_source`` = |P(delta_src) - delta_src| by the project's stride
    (``source_converged``: <= ``SOURCE_RESIDUAL_TOL``, i.e. the source's point is a
    periodic gait; its solver accepted residuals up to ~1e-3, e.g. past the fold); the
    project's fixed point by Newton from delta_src and its exact multiplier.
    ``multiplier_comparable``: the source converged, delta_src >= ``SOURCE_GRAZING_MARGIN``
    and |lambda_src| < ``SOURCE_LAMBDA_MAX`` (closer to grazing the source's central
    difference meets its own no-flight sentinel). The source's g~ sweep saved |lambda|,
    its beta sweep lambda: the multipliers agree if the values or the moduli do."""
    from slip_envs.analysis.fixed_points import find_fixed_point

    rows = []
    for p in points:
        model = _touchdown(p["k_tilde"], g_tilde)
        d0 = p["delta"]
        s0 = model.stride([d0], [beta])
        res = abs(s0.state[0] - d0) if s0.failure is None else math.inf
        fp = find_fixed_point(model, [d0], [beta])
        lam = float(fp.nontrivial[0].real) if fp.converged else math.nan
        d = float(fp.state[0]) if fp.converged else math.nan
        tol = SOURCE_LAMBDA_RTOL * max(1.0, abs(lam))
        lam_ok = bool(abs(lam - p["multiplier"]) <= tol
                      or abs(abs(lam) - abs(p["multiplier"])) <= tol)
        delta_ok = bool(fp.converged and abs(d - d0) <= SOURCE_DELTA_TOL)
        converged_src = bool(res <= SOURCE_RESIDUAL_TOL)
        rows.append({**p, "residual_at_source": float(res),
                     "source_converged": converged_src,
                     "multiplier_comparable": bool(converged_src and d0 >= SOURCE_GRAZING_MARGIN
                                                   and abs(p["multiplier"]) < SOURCE_LAMBDA_MAX),
                     "project_delta": d, "project_multiplier": lam,
                     "project_stable": bool(fp.stable), "project_converged": bool(fp.converged),
                     "delta_error": abs(d - d0),
                     "multiplier_error": min(abs(lam - p["multiplier"]),
                                             abs(abs(lam) - abs(p["multiplier"]))),
                     "delta_agrees": delta_ok, "multiplier_agrees": lam_ok,
                     "stability_agrees": bool(fp.stable == p["stable"])})
    return rows


def _draw_branches(ax_x: Any, ax_l: Any, branches: Sequence[Any], colour: str, label: str) -> None:
    from slip_envs.analysis.plots import plot_branch

    for i, br in enumerate(branches):
        plot_branch(br, ax_state=ax_x, ax_multiplier=ax_l, colour=colour,
                    label=label if i == 0 else None)


def figure_slip_source_branches(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """SLIP branches in the source's system against k~ (module docstring)."""
    plt = _pyplot()
    out = Path(out)
    betas = SOURCE_BETAS_DEG if not quick else (72.0,)
    gts = SOURCE_G_TILDES if not quick else (SOURCE_G_TILDE,)
    k_range = SOURCE_K_RANGE if not quick else (12.0, 20.0)
    mats = {"beta": load_source_mat(SOURCE_BETA_FILE), "g": load_source_mat(SOURCE_G_FILE)}
    src = {key: (source_fixed_points(m) if m is not None else None) for key, m in mats.items()}
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex="col")
    colours = plt.cm.viridis(np.linspace(0, 0.9, max(len(betas), len(gts))))
    done: dict[tuple[float, float], list[Any]] = {}
    data: dict[str, Any] = {"system": "SLIP touchdown section, m = l0 = 1, touchdown speed 1",
                            "k_range": list(k_range), "beta_sweep": [], "g_sweep": [],
                            "source_available": all(v is not None for v in src.values()),
                            "source_files": [SOURCE_BETA_FILE, SOURCE_G_FILE]}
    for panel, key, values, fixed in (
            (0, "beta_sweep", betas, SOURCE_G_TILDE), (1, "g_sweep", gts, SOURCE_BETA_DEG)):
        ax_x, ax_l = axes[0, panel], axes[1, panel]
        for c, v in zip(colours, values):
            beta_deg, g = (v, fixed) if key == "beta_sweep" else (fixed, v)
            beta = math.radians(beta_deg)
            if (beta_deg, g) not in done:  # (72 deg, 0.46) is in both sweeps
                done[(beta_deg, g)] = source_branches(beta, g, k_range,
                                                      n_seeds=2 if quick else 8, quick=quick)
            brs = done[(beta_deg, g)]
            label = (f"β = {beta_deg:g}°" if key == "beta_sweep" else f"g̃ = {g:g}")
            _draw_branches(ax_x, ax_l, brs, c, label)
            entry: dict[str, Any] = {"beta_deg": beta_deg, "g_tilde": g,
                                     "branches": [_branch_json(b) for b in brs]}
            table = src["beta" if key == "beta_sweep" else "g"]
            if table is not None:
                match = [s for s in table if abs(s["g_tilde"] - g) < 1e-9
                         and abs(math.degrees(s["beta"]) - beta_deg) < 1e-6]
                if match:
                    pts = [p for p in match[0]["points"]
                           if k_range[0] <= p["k_tilde"] <= k_range[1]]
                    rows = compare_with_source(pts, beta, g)
                    entry["source"] = rows
                    good = [r for r in rows if r["source_converged"]]
                    entry["source_agreement"] = {
                        "points": len(rows), "source_converged": len(good),
                        "delta_agrees": sum(r["delta_agrees"] for r in good),
                        "multiplier_comparable": sum(r["multiplier_comparable"] for r in rows),
                        "multiplier_agrees": sum(r["multiplier_agrees"] for r in rows
                                                 if r["multiplier_comparable"]),
                        "stability_agrees": sum(r["stability_agrees"] for r in rows
                                                if r["multiplier_comparable"]),
                        "max_delta_error": max((r["delta_error"] for r in good), default=0.0),
                        "max_multiplier_error": max((r["multiplier_error"] for r in rows
                                                     if r["multiplier_comparable"]), default=0.0)}
                    for stable in (True, False):
                        sel = [r for r in rows if r["stable"] == stable]
                        if sel:
                            kw = dict(marker="o" if stable else "x", ls="none", ms=4,
                                      color=c, mfc="none" if stable else None)
                            ax_x.plot([r["k_tilde"] for r in sel], [r["delta"] for r in sel],
                                      **kw)
                            ax_l.plot([r["k_tilde"] for r in sel],
                                      [r["multiplier"] for r in sel], **kw)
            data[key].append(entry)
        ax_x.set_ylabel("touchdown velocity angle δ* [rad]")
        ax_l.set_ylabel("nontrivial multiplier λ [-]")
        ax_l.set_xlabel("dimensionless stiffness k̃ = k l0² / (m v²) [-]")
        ax_l.axhline(1.0, color="0.6", lw=0.8)
        ax_l.axhline(-1.0, color="0.6", lw=0.8)
        ax_l.set_ylim(-3.0, 3.0)
        ax_x.set_title(f"g̃ = {SOURCE_G_TILDE:g}, β varies" if key == "beta_sweep"
                       else f"β = {SOURCE_BETA_DEG:g}°, g̃ varies")
    from matplotlib.lines import Line2D

    for panel in (0, 1):
        h, _ = axes[0, panel].get_legend_handles_labels()
        extra = [Line2D([], [], color="k", ls="-", label="project, stable"),
                 Line2D([], [], color="k", ls="--", label="project, unstable"),
                 Line2D([], [], color="k", marker="o", mfc="none", ls="none",
                        label="source, stable" + (" (saved |λ|)" if panel else "")),
                 Line2D([], [], color="k", marker="x", ls="none", label="source, unstable"),
                 Line2D([], [], color="k", marker="v", ls="none", label="fold"),
                 Line2D([], [], color="k", marker="s", ls="none", label="flip")]
        axes[0, panel].legend(handles=h + extra, fontsize=7, loc="upper left",
                              bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle("SLIP periodic gaits in the source's dimensionless system "
                 "(lines: continuation; markers: the source's saved fixed points)")
    fig.tight_layout()
    return _save(fig, out, "slip_source_branches", data)


# --- Seyfarth's J-shaped region ----------------------------------------------------------------
def figure_seyfarth_region(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """The stable region of SLIP in (beta, k) with its edges located by continuation."""
    from slip_envs.analysis.continuation import continue_branch
    from slip_envs.analysis.fixed_points import find_fixed_point
    from slip_envs.analysis.sweeps import SLIPApexSweep, stability_map
    from slip_envs.models.slip import SLIP, SLIPParams

    plt = _pyplot()
    out = Path(out)
    spec = SLIPApexSweep()
    E = spec.total_energy
    n_map = 10 if quick else 60
    n_edges = 1 if quick else 24
    ks = np.linspace(*SEYFARTH_K_RANGE, n_map)
    betas = np.radians(np.linspace(*SEYFARTH_BETA_RANGE_DEG, n_map))
    sm = stability_map(spec, ks, betas, workers=1 if quick else 2, progress=not quick)
    edges = []
    # edges on rows of the map (so the two can be compared) and at Seyfarth's 20 kN/m
    step = max(1, n_map // n_edges)
    k_edges = sorted({*ks[1::step].tolist(), SEYFARTH_K_REF})
    lo_b, hi_b = (math.radians(v) for v in SEYFARTH_BETA_RANGE_DEG)
    for k in k_edges:
        model = SLIP(SLIPParams(m=spec.m, k=float(k), l0=spec.l0, g=spec.g))
        # a stable gait of this k to start from: the most stable one of the map's nearest
        # row, solved again at this k
        row = int(np.argmin(np.abs(ks - k)))
        cand = [p for p in sm.points if p["row"] == row and p["stable"]]
        if not cand:
            continue
        best = min(cand, key=lambda p: p["max_abs"])
        fp = find_fixed_point(model, best["state"], best["action"], energy=E)
        if not fp.stable:
            continue
        best = {"state": fp.state, "action": fp.action}
        try:
            br = continue_branch(model, best["state"], "beta", action=best["action"], energy=E,
                                 bounds=(lo_b, hi_b), direction="both", switch=False,
                                 max_points=150)
        except ValueError:
            continue
        entry = {"k": float(k), "fold": None, "flip": None}
        for b in br.bifurcations:
            if b.kind in ("fold", "flip") and entry[b.kind] is None:
                # the edges of the stable band: the bifurcations next to a stable point
                side = [br.points[b.index], br.points[min(b.index + 1, len(br.points) - 1)]]
                if any(p.stable for p in side):
                    entry[b.kind] = float(b.value)
        edges.append(entry)
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    sm.plot(ax=ax, title="")
    for kind, style in (("fold", "v-"), ("flip", "s-")):
        pts = [(e[kind], e["k"]) for e in edges if e[kind] is not None]
        if pts:
            b, k = zip(*pts)
            ax.plot(np.degrees(b), k, style, color="tab:red" if kind == "fold" else "tab:orange",
                    ms=4, lw=1.2, label=f"{kind} (continuation)")
    ax.set_xlabel("touchdown angle β [deg]")
    ax.set_ylabel("leg stiffness k [N/m]")
    ax.set_title(f"SLIP stable region, E = {E:.1f} J (1 m apex at 5 m/s), m = {spec.m:g} kg")
    handles, labels = ax.get_legend_handles_labels()
    old = ax.get_legend()
    if old is not None:
        handles = list(old.legend_handles) + handles
        labels = [t.get_text() for t in old.get_texts()] + labels
        old.remove()
    ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.25, 1.0),
              borderaxespad=0.0)
    data = {"energy": E, "m": spec.m, "l0": spec.l0, "g": spec.g,
            "map": {"k": ks.tolist(), "beta": betas.tolist(), "stable": sm.stable.tolist(),
                    "max_abs": np.where(np.isfinite(sm.max_abs), sm.max_abs, -1.0).tolist(),
                    "n_fixed": sm.n_fixed.tolist(), "summary": sm.summary()},
            "edges": edges}
    return _save(fig, out, "seyfarth_region", data)


# --- rollouts ---------------------------------------------------------------------------------------
def _controller(env: Any, state0: np.ndarray) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray], dict[str, Any]]:
    """(gait state, controller, description): the model's documented reference gait
    (:class:`~slip_envs.models.base.HasNominalState`) polished, or else the periodic gait
    nearest ``state0`` (the action free, least squares), and the better of the held
    action and LQR on the stride map's linearization there."""
    from slip_envs.analysis.fixed_points import find_fixed_point, has_ability
    from slip_envs.analysis.linearize import linearize
    from slip_envs.models.base import HasNominalState

    model = env.unwrapped.model
    low = env.action_space.low.astype(np.float64)
    high = env.action_space.high.astype(np.float64)
    mid = 0.5 * (low + high)
    if has_ability(model, HasNominalState):
        state0, mid = (np.asarray(v, dtype=np.float64) for v in model.nominal_state())
    fp = find_fixed_point(model, state0, mid, free_action=True)
    xs, us = (fp.state, fp.action) if np.isfinite(fp.state).all() else (state0, mid)
    us = np.clip(us, low, high)
    held = {"kind": "held action", "K": np.zeros((us.size, xs.size))}
    best, radius = held, math.inf
    try:
        _, Jx, Ju = linearize(model, xs, us)
        radius = float(np.max(np.abs(np.linalg.eigvals(Jx))))
        import scipy.linalg

        S = scipy.linalg.solve_discrete_are(Jx, Ju, np.eye(xs.size), np.eye(us.size))
        K = -np.linalg.solve(Ju.T @ S @ Ju + np.eye(us.size), Ju.T @ S @ Jx)
        r_lqr = float(np.max(np.abs(np.linalg.eigvals(Jx + Ju @ K))))
        if r_lqr < radius - 1e-9:
            best, radius = {"kind": "LQR (Q = I, R = I)", "K": K}, r_lqr
    except (ValueError, np.linalg.LinAlgError):
        pass
    K = best["K"]

    def policy(x: np.ndarray) -> np.ndarray:
        return np.clip(us + K @ (np.asarray(x, dtype=np.float64) - xs), low, high)

    return xs, policy, {"controller": best["kind"], "gait_state": xs.tolist(),
                        "gait_action": us.tolist(), "closed_loop_radius": radius,
                        "gait_converged": bool(fp.converged)}


def figure_rollouts(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """One GIF per env (``out/rollouts_<env>.gif``) and a PNG strip of first frames."""
    import gymnasium as gym
    from matplotlib.animation import FuncAnimation, PillowWriter

    import slip_envs

    plt = _pyplot()
    out = Path(out)
    steps = QUICK_ROLLOUT_STEPS if quick else ROLLOUT_STEPS
    data: dict[str, Any] = {"seed": ROLLOUT_SEED, "steps": steps, "envs": {}}
    firsts = []
    for env_id in slip_envs.ENV_IDS:
        env = gym.make(env_id, render_mode="rgb_array")
        _, info = env.reset(seed=ROLLOUT_SEED)
        xs, policy, desc = _controller(env, np.asarray(info["state"], dtype=np.float64))
        x0 = xs + ROLLOUT_PERTURBATION * (np.asarray(info["state"], dtype=np.float64) - xs)
        env.reset(seed=ROLLOUT_SEED, options={"state": x0})
        frames, states, failure = [], [env.unwrapped.state.tolist()], None
        for _ in range(steps):
            _, _, term, trunc, inf = env.step(policy(env.unwrapped.state))
            frames.append(env.render())
            states.append(env.unwrapped.state.tolist())
            if term or trunc:
                failure = inf.get("failure")
                break
        env.close()
        short = env_id.split("/")[-1].replace("-", "_").lower()
        gif = out / f"rollouts_{short}.gif"
        fig = plt.figure(figsize=(frames[0].shape[1] / 100, frames[0].shape[0] / 100), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.axis("off")
        im = ax.imshow(frames[0])
        label = ax.text(0.99, 0.02, "", transform=ax.transAxes, ha="right", va="bottom",
                        fontsize=8, color="0.2")

        def update(i, im=im, frames=frames, label=label):
            im.set_data(frames[i])
            label.set_text(f"stride {i + 1} of {len(frames)}")
            return (im, label)

        anim = FuncAnimation(fig, update, frames=len(frames), blit=True)
        anim.save(gif, writer=PillowWriter(fps=ROLLOUT_FPS))
        plt.close(fig)
        firsts.append((env_id, frames[0]))
        data["envs"][env_id] = {**desc, "gif": str(gif), "frames": len(frames),
                                "frame_shape": list(frames[0].shape), "failure": failure,
                                "states": states}
    fig, axes = plt.subplots(len(firsts), 1, figsize=(6.4, 3.2 * len(firsts)))
    for ax, (env_id, fr) in zip(np.atleast_1d(axes), firsts):
        ax.imshow(fr)
        ax.set_title(f"{env_id}: first stride (frame {fr.shape[1]} x {fr.shape[0]} px)",
                     fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, out, "rollouts", data)
