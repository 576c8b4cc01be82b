"""How body inertia changes the stability of SLIP running, and which spoked runners run
stably without control (docs/models.md, "Spoked runner"; notes §3.1).

Two questions, answered with the generic analysis tools (``stability_map``,
``find_fixed_point``, ``locate_bifurcation``) on the models of
:mod:`slip_envs.models.flywheel` and :mod:`slip_envs.models.spoked`:

1. **Flywheel SLIP** (placed leg, apex section (y, vx, ω)). At the Seyfarth runner's
   energy (m = 80 kg, k = 20 kN/m, l0 = 1 m, E of a 1 m apex at 5 m/s), for which fixed
   touchdown angles β is the periodic gait stable, as the body's radius of gyration
   r_g/l0 grows from 0 (SLIP: 66.3055°–68.8536°)? The stable cells of a stability map
   over (r_g/l0, β) bracket the band; its edges are then located exactly as bifurcations
   (fold: a multiplier +1, two branches merge; flip: −1) by ``locate_bifurcation``.
2. **Spoked runner** (d spokes, liftoff section (θ, l̇, θ̇), passive: κ = 1). Over the
   spoke count d and the energy (labelled by the rolling speed v, E = m g l0 +
   ½ (m + I/l0²) v², see ``SpokedRunner.rolling_energy``), where are there stable
   passive gaits? Gaits are searched along the symmetric liftoff states of each energy,
   which come in two branches (slow spin with a high flight, fast spin with a flat one).

Multipliers of these runners (recorded in the study's JSON, with a numerical check).
Every periodic gait keeps its energy, so its touchdown is lossless (matched spin), and
since the impact loss is quadratic in the spin mismatch, energy is conserved to first
order around a gait: ∇Eᵀ J = ∇Eᵀ. The gaits form one-parameter families over the energy
(the symmetric gaits), and ∇E carries the *family multiplier* 1 (right eigenvector: the
family's tangent), which the analysis labels trivial. The flywheel SLIP has in addition
an exact multiplier 0: the stance depends on (y, vx, ω) only through the two
post-impact rates (l̇, θ̇⁺), so the 3x3 return map has rank 2; its stability rests on
one multiplier λ, as SLIP's does. The spoked runner has two nontrivial multipliers
(the spin also sets the next spoke's landing time), often a complex pair.

Run ``python -m slip_envs.analysis spoked-study --out DIR`` (writes spoked_study.json and
spoked_study.png), or :func:`figure_spoked_study`. A later ``continue_branch`` (pseudo-
arclength continuation) can trace each band edge in r_g/l0 directly; the study brackets
them on the map's grid and refines them with ``locate_bifurcation`` meanwhile.
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slip_envs._extras import progress_bar
from slip_envs.analysis._cli import positive_float, positive_int, real_arg, write_json
from slip_envs.analysis.sweeps import HEIGHT_MARGIN, SweepSpec, stability_map

DEG = math.pi / 180.0  #: one degree [rad]
SEYFARTH = {"m": 80.0, "k": 20_000.0, "l0": 1.0, "g": 9.81}  #: SI, Seyfarth et al. (2002)
APEX_HEIGHT = 1.0  #: apex height defining the study's energy [m] ...
APEX_SPEED = 5.0  #: ... and apex speed [m/s]: E = m g y + m v²/2 = 1784.8 J
SLIP_BAND_DEG = (66.3055, 68.8536)  #: SLIP's stable β band at that energy [deg] (r_g = 0)
RG_MAX = 0.5  #: largest r_g/l0 of the full study [-]
N_RG = 11  #: r_g/l0 grid points [-]
BETA_RANGE_DEG = (62.0, 74.0)  #: β grid [deg]
N_BETA = 49  #: β grid points (0.25°)
D_RANGE = (2, 10)  #: spoke counts d [-]
SPEED_RANGE = (1.5, 10.0)  #: rolling speeds v [m/s]
N_SPEED = 18  #: speed grid points (0.5 m/s)
SPOKED_R_G = 0.2  #: the spoked runner's r_g [m] (notes §4.3: r_g/l0 ≈ 0.2)
N_SCAN_SPOKED = 20  #: symmetric liftoff states scanned per branch and cell
BRANCHES = ("slow", "fast")  #: the two symmetric branches (spin below / above the minimum)
QUICK = {"rg": (0.0, 0.2), "beta": (64.0, 71.0, 15), "d": (3, 6), "speed": (3.0, 7.0, 3)}
FAMILY_STEP = 1e-3  #: relative perturbation of the second-order loss check [-]
FIG_SIZE = (13.0, 9.0)  #: figure size [inch]
SPOKED_CMAP_MIN = 0.5  #: colour scale floor of the spoked gaits' max |λ| [-]
DPI = 110  #: figure resolution [dots per inch]


def study_energy(m: float = SEYFARTH["m"], g: float = SEYFARTH["g"]) -> float:
    """E [J] of a 1 m apex at 5 m/s without spin (the energy of Seyfarth's map)."""
    return m * g * APEX_HEIGHT + 0.5 * m * APEX_SPEED ** 2


# --- the sweeps ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FlywheelApexSweep(SweepSpec):
    """Flywheel SLIP on the apex section: rows r_g/l0 [-], columns β [rad], one energy [J].

    Starts are apex states on the energy level whose spin matches the touchdown (no
    impact loss), ordered by apex height, which is the bracketed coordinate (every
    periodic gait has matched spin, so the scan passes through all of them)."""

    row_name: str = "r_g/l0"
    col_name: str = "beta"
    row_unit: str = "1"
    col_unit: str = "rad"
    col_display_scale: float = 180.0 / math.pi
    col_display_unit: str = "deg"
    m: float = SEYFARTH["m"]
    k: float = SEYFARTH["k"]
    l0: float = SEYFARTH["l0"]
    g: float = SEYFARTH["g"]
    total_energy: float = study_energy()

    def model(self, r, c):
        from slip_envs.models.flywheel import FlywheelSLIP, FlywheelSLIPParams

        return FlywheelSLIP(FlywheelSLIPParams(m=self.m, k=self.k, l0=self.l0, g=self.g,
                                               r_g=float(r) * self.l0))

    def action(self, r, c):
        return np.array([float(c)])

    def energy(self, r, c):
        return self.total_energy

    def scan_states(self, r, c):
        model = self.model(r, c)
        y_lo = self.l0 * math.sin(c) + HEIGHT_MARGIN
        y_hi = self.total_energy / (self.m * self.g) - 1e3 * HEIGHT_MARGIN
        out = []
        for y in np.linspace(y_lo, y_hi, self.n_scan):
            try:
                out.append(model.matched_state(float(y), self.total_energy, float(c)))
            except ValueError:
                continue
        return np.array(out) if out else np.zeros((0, 3))

    def scan_state(self, r, c, value, a, b):
        """The matched apex state at height ``value`` on the energy level."""
        try:
            return self.model(r, c).matched_state(float(value), self.total_energy, float(c))
        except ValueError:
            return a + 0.5 * (b - a)


@dataclass(frozen=True)
class SpokedSweep(SweepSpec):
    """Passive spoked runner on the liftoff section: rows d [-], columns the rolling speed
    v [m/s] that labels the energy (``SpokedRunner.rolling_energy``).

    Starts are the symmetric liftoff states of that energy on one ``branch`` (0: slow
    spin, 1: fast), ordered by the liftoff angle θ in (π/2, π/2 + π/d), which is the
    bracketed coordinate."""

    row_name: str = "d"
    col_name: str = "v"
    row_unit: str = "1"
    col_unit: str = "m/s"
    m: float = SEYFARTH["m"]
    k: float = SEYFARTH["k"]
    l0: float = SEYFARTH["l0"]
    g: float = SEYFARTH["g"]
    r_g: float = SPOKED_R_G
    branch: int = 1
    kappa: float = 1.0
    n_scan: int = N_SCAN_SPOKED

    def model(self, r, c):
        from slip_envs.models.spoked import SpokedRunner, SpokedRunnerParams

        return SpokedRunner(SpokedRunnerParams(m=self.m, k=self.k, l0=self.l0, g=self.g,
                                               r_g=self.r_g, d=int(round(r))))

    def action(self, r, c):
        return np.array([self.kappa])

    def energy(self, r, c):
        return self.model(r, c).rolling_energy(float(c))

    def _state(self, model, theta, E):
        w = model.symmetric_spins(theta, E)[self.branch]
        return None if not math.isfinite(w) else model.symmetric_state(theta, w)

    def scan_states(self, r, c):
        model = self.model(r, c)
        E = model.rolling_energy(float(c))
        lo = 0.5 * math.pi
        hi = lo + math.pi / model.params.d
        out = []
        for th in np.linspace(lo, hi, self.n_scan + 2)[1:-1]:
            x = self._state(model, float(th), E)
            if x is not None:
                out.append(x)
        return np.array(out) if out else np.zeros((0, 3))

    def scan_state(self, r, c, value, a, b):
        """The symmetric liftoff state at angle ``value`` on the energy level."""
        model = self.model(r, c)
        x = self._state(model, float(value), model.rolling_energy(float(c)))
        return a + 0.5 * (b - a) if x is None else x


# --- part 1: the β band of the flywheel SLIP ----------------------------------------------
def _edge(spec: FlywheelApexSweep, r: float, point: dict[str, Any]) -> dict[str, Any]:
    """Locate the bifurcation at the end of the band next to a stable map point: a fold
    when its multiplier is positive (it leaves through +1), a flip when negative."""
    from slip_envs.analysis.fixed_points import locate_bifurcation

    kind = "fold" if point["lambda_re"] > 0.0 else "flip"
    model = spec.model(r, point["col_value"])
    b = locate_bifurcation(model, point["state"], point["action"], kind=kind, parameter="beta",
                           energy=spec.total_energy)
    return {"kind": kind, "beta_deg": math.degrees(b.value), "converged": bool(b.converged),
            "state": b.fixed_point.state.tolist(), "test_function": float(b.test_function)}


def flywheel_band(rg_values: Sequence[float], beta_values: Sequence[float], *,
                  workers: int = 2, progress: bool = True) -> dict[str, Any]:
    """The stable β band of the flywheel SLIP for each r_g/l0 (module docstring, part 1).

    Returns the stability map (JSON form) and, per r_g/l0, the band's grid cells and
    its edges located as bifurcations (β [deg], kind, converged)."""
    spec = FlywheelApexSweep()
    smap = stability_map(spec, rg_values, beta_values, workers=workers, progress=progress)
    rows = []
    bar = progress_bar(len(smap.row_values), "band edges", "r_g") if progress else None
    for i, r in enumerate(smap.row_values):
        stable = [p for p in smap.points if p["row"] == i and p["stable"]]
        row: dict[str, Any] = {"r_g_over_l0": float(r), "stable_cells": len(stable)}
        if stable:
            lo = min(stable, key=lambda p: p["col_value"])
            hi = max(stable, key=lambda p: p["col_value"])
            row["grid_deg"] = [math.degrees(lo["col_value"]), math.degrees(hi["col_value"])]
            row["low"] = _edge(spec, float(r), lo)
            row["high"] = _edge(spec, float(r), hi)
            row["band_deg"] = [row["low"]["beta_deg"], row["high"]["beta_deg"]]
            row["lambda_at_68deg"] = _lambda_at(smap, i, 68.0 * DEG)
        rows.append(row)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {"spec": spec.describe(), "energy_J": spec.total_energy, "rows": rows,
            "map": _map_summary(smap)}


def _lambda_at(smap, i: int, beta: float) -> float | None:
    """The most stable gait's multiplier λ at the grid column nearest to β (or None)."""
    j = int(np.argmin(np.abs(smap.col_values - beta)))
    pts = [p for p in smap.points if p["row"] == i and p["col"] == j]
    if not pts:
        return None
    return float(min(pts, key=lambda p: p["max_abs"])["lambda_re"])


def _map_summary(smap) -> dict[str, Any]:
    return {"row_values": smap.row_values.tolist(), "col_values": smap.col_values.tolist(),
            "max_abs": np.where(np.isfinite(smap.max_abs), smap.max_abs, np.nan).tolist(),
            "stable": smap.stable.tolist(), "n_fixed": smap.n_fixed.tolist(),
            "points": smap.points, "summary": smap.summary()}


# --- part 2: passive spoked running -------------------------------------------------------
def spoked_map(d_values: Sequence[int], speeds: Sequence[float], *, workers: int = 2,
               progress: bool = True) -> dict[str, Any]:
    """Periodic passive gaits of the spoked runner over (d, rolling speed), on both
    symmetric branches; per d the speeds with a stable gait and the gaits' facts."""
    out: dict[str, Any] = {"branches": {}}
    for b, name in enumerate(BRANCHES):
        spec = SpokedSweep(branch=b)
        smap = stability_map(spec, [float(d) for d in d_values], speeds, workers=workers,
                             progress=progress)
        per_d = []
        for i, d in enumerate(smap.row_values):
            pts = [p for p in smap.points if p["row"] == i]
            stable_v = sorted({p["col_value"] for p in pts if p["stable"]})
            per_d.append({"d": int(d), "gaits": len(pts), "stable_speeds": stable_v,
                          "stable_intervals": speed_intervals(stable_v, smap.col_values),
                          "best_max_abs": (min(p["max_abs"] for p in pts) if pts else None)})
        out["branches"][name] = {"spec": spec.describe(), "per_d": per_d,
                                 "map": _map_summary(smap)}
    out["r_g"] = SPOKED_R_G
    return out


# --- the family multiplier, checked numerically -------------------------------------------
def family_check(model: Any, state: np.ndarray, action: np.ndarray, energy: float
                 ) -> dict[str, Any]:
    """At the gait ``state``: (a) ∇Eᵀ J − ∇Eᵀ (relative): ∇E is a left eigenvector with
    multiplier 1; (b) J t − t for the family tangent t = dx*/dE (neighbouring gaits at
    E ± δE); (c) the energy lost by one stride from x* + ε e_i, for ε and 2ε: a ratio ~4
    is a second-order loss."""
    from slip_envs.analysis.fixed_points import find_fixed_point
    from slip_envs.analysis.linearize import return_map_jacobian

    J = return_map_jacobian(model, state, action)
    gE = np.asarray(model.energy_gradient(state))
    left = float(np.max(np.abs(gE @ J - gE)) / np.max(np.abs(gE)))
    dE = 1e-4 * energy
    fp_p = find_fixed_point(model, state, action, energy=energy + dE)
    fp_m = find_fixed_point(model, state, action, energy=energy - dE)
    tangent = (fp_p.state - fp_m.state) / (2 * dE)
    right = float(np.max(np.abs(J @ tangent - tangent)) / np.max(np.abs(tangent)))
    ratios = []
    scale = np.maximum(np.abs(state), 1.0)
    for i in range(len(state)):
        losses = []
        for eps in (FAMILY_STEP, 2 * FAMILY_STEP):
            x = state.copy()
            x[i] += eps * scale[i]
            s = model.stride(x, action)
            losses.append(s.info["impact_loss"] if s.ok else math.nan)
        ratios.append(losses[1] / losses[0] if losses[0] > 0 else math.nan)
    return {"left_eigenvector_error": left, "family_tangent_error": right,
            "converged_neighbours": bool(fp_p.converged and fp_m.converged),
            "loss_ratio_2eps_over_eps": ratios}


def _family_checks(quick: bool) -> list[dict[str, Any]]:
    from slip_envs.models.flywheel import FlywheelSLIP, FlywheelSLIPParams
    from slip_envs.models.spoked import SpokedRunner, SpokedRunnerParams

    out = []
    E = study_energy()
    for r in ((0.2,) if quick else (0.1, 0.3)):
        m = FlywheelSLIP(FlywheelSLIPParams(r_g=r))
        x, u = m.nominal_state()
        out.append({"model": "FlywheelSLIP", "r_g": r, "beta_deg": 68.0,
                    **family_check(m, x, u, E)})
    for d in ((6,) if quick else (5, 7)):
        m = SpokedRunner(SpokedRunnerParams(d=d, r_g=SPOKED_R_G))
        E = m.rolling_energy(6.0)
        x = m.periodic_symmetric(E, branch=1)
        out.append({"model": "SpokedRunner", "d": d, "speed": 6.0,
                    **family_check(m, x, np.array([1.0]), E)})
    return out


# --- the study ----------------------------------------------------------------------------
def run_study(rg_values: Sequence[float], beta_values_deg: Sequence[float],
              d_values: Sequence[int], speeds: Sequence[float], *, workers: int = 2,
              progress: bool = True, quick: bool = False) -> dict[str, Any]:
    """Both parts and the family-multiplier checks; a JSON-ready dict."""
    t0 = time.perf_counter()
    band = flywheel_band(rg_values, np.radians(beta_values_deg), workers=workers,
                         progress=progress)
    spoked = spoked_map(d_values, speeds, workers=workers, progress=progress)
    checks = _family_checks(quick)
    r0 = next((r for r in band["rows"] if r["r_g_over_l0"] == 0.0 and "band_deg" in r), None)
    return {
        "config": {"params": SEYFARTH, "apex_height_m": APEX_HEIGHT, "apex_speed_m_s": APEX_SPEED,
                   "energy_J": study_energy(), "rg_over_l0": list(map(float, rg_values)),
                   "beta_deg": list(map(float, beta_values_deg)), "d": list(map(int, d_values)),
                   "speeds_m_s": list(map(float, speeds)), "spoked_r_g_m": SPOKED_R_G,
                   "quick": quick},
        "slip_band_deg": list(SLIP_BAND_DEG),
        "slip_band_reproduced_deg": None if r0 is None else r0["band_deg"],
        "flywheel": band, "spoked": spoked, "family_checks": checks,
        "wall_time_s": time.perf_counter() - t0,
    }


def grids(quick: bool = False, *, rg_max: float = RG_MAX, n_rg: int = N_RG,
          beta_range: Sequence[float] = BETA_RANGE_DEG, n_beta: int = N_BETA,
          d_range: Sequence[int] = D_RANGE, speed_range: Sequence[float] = SPEED_RANGE,
          n_speed: int = N_SPEED) -> dict[str, Any]:
    """The study's grids (the full ones, or the small ``quick`` ones for tests)."""
    if quick:
        return {"rg_values": list(QUICK["rg"]), "beta_values_deg": np.linspace(*QUICK["beta"]),
                "d_values": list(QUICK["d"]), "speeds": np.linspace(*QUICK["speed"])}
    return {"rg_values": np.linspace(0.0, rg_max, n_rg),
            "beta_values_deg": np.linspace(beta_range[0], beta_range[1], n_beta),
            "d_values": list(range(int(d_range[0]), int(d_range[1]) + 1)),
            "speeds": np.linspace(speed_range[0], speed_range[1], n_speed)}


# --- figure -------------------------------------------------------------------------------
def plot_study(study: dict[str, Any], path: str | Path | None = None):
    """Four panels: the stable β band against r_g/l0 (with SLIP's), max |λ| over
    (r_g/l0, β), the spoked runner's stable (d, v) cells per branch, and max |λ| against
    v for each d on the fast branch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=FIG_SIZE)
    fly = study["flywheel"]
    rows = [r for r in fly["rows"] if "band_deg" in r]
    a = ax[0, 0]
    if rows:
        rg = [r["r_g_over_l0"] for r in rows]
        lo = [r["band_deg"][0] for r in rows]
        hi = [r["band_deg"][1] for r in rows]
        a.fill_between(rg, lo, hi, color="tab:green", alpha=0.35, label="stable (edges located)")
        a.plot(rg, lo, "o-", color="tab:green", ms=3)
        a.plot(rg, hi, "o-", color="tab:green", ms=3)
        for r in rows:
            for key, mk in (("low", "^"), ("high", "v")):
                a.plot(r["r_g_over_l0"], r["band_deg"][0 if key == "low" else 1], mk,
                       color="k" if r[key]["kind"] == "fold" else "tab:red", ms=5)
    for b in study["slip_band_deg"]:
        a.axhline(b, color="0.4", ls="--", lw=0.8)
    a.plot([], [], "k^", label="fold (λ = +1)")
    a.plot([], [], "v", color="tab:red", label="flip (λ = −1)")
    a.plot([], [], "--", color="0.4", label="SLIP band (r_g = 0)")
    a.set_xlabel("body radius of gyration r_g / l0 [-]")
    a.set_ylabel("touchdown angle β [deg]")
    a.set_title("flywheel SLIP: stable β band, E of a 1 m apex at 5 m/s")
    a.legend(fontsize=7)
    a = ax[0, 1]
    mp = fly["map"]
    M = np.array(mp["max_abs"], dtype=float)
    rgv = np.array(mp["row_values"])
    bv = np.degrees(np.array(mp["col_values"]))
    im = a.pcolormesh(bv, rgv, np.where(M < 1.0, M, np.nan), shading="nearest", cmap="viridis",
                      vmin=0.0, vmax=1.0)
    a.pcolormesh(bv, rgv, np.where(M >= 1.0, 1.0, np.nan), shading="nearest", cmap="Greys",
                 vmin=0.0, vmax=2.0)
    fig.colorbar(im, ax=a, label="max |λ| of the most stable gait [-] (grey: unstable)")
    a.set_xlabel("touchdown angle β [deg]")
    a.set_ylabel("r_g / l0 [-]")
    a.set_title("flywheel SLIP: multipliers (white: no gait)")
    a = ax[1, 0]
    sp = study["spoked"]["branches"]
    colorbar = None
    for k, (name, off, mk) in enumerate((("slow", -0.12, "s"), ("fast", 0.12, "o"))):
        pts = sp[name]["map"]["points"]
        if not pts:
            continue
        best: dict[tuple[float, float], float] = {}
        for p in pts:
            key = (p["row_value"], p["col_value"])
            best[key] = min(best.get(key, math.inf), p["max_abs"])
        ds = np.array([q[0] for q in best]) + off
        vs = np.array([q[1] for q in best])
        mx = np.array(list(best.values()))
        st = mx < 1.0
        if st.any():
            sc = a.scatter(vs[st], ds[st], c=mx[st], cmap="viridis", vmin=SPOKED_CMAP_MIN,
                           vmax=1.0, marker=mk, s=30, label=f"{name} spin, stable")
            colorbar = sc
        if (~st).any():
            a.scatter(vs[~st], ds[~st], facecolors="none", edgecolors="0.5", marker=mk, s=22,
                      label=f"{name} spin, unstable")
    a.set_xlabel("rolling speed v [m/s] (energy m g l0 + ½ (m + I/l0²) v²)")
    a.set_ylabel("spokes d [-]")
    if colorbar is not None:
        fig.colorbar(colorbar, ax=a, label="max |λ| of a stable gait [-]")
    a.set_title(f"passive spoked runner (r_g = {study['spoked']['r_g']:g} m): periodic gaits")
    a.legend(fontsize=7, loc="upper left")
    a = ax[1, 1]
    pts = sp["fast"]["map"]["points"]
    for d in sorted({p["row_value"] for p in pts}):
        q = sorted([p for p in pts if p["row_value"] == d], key=lambda p: p["col_value"])
        a.plot([p["col_value"] for p in q], [p["max_abs"] for p in q], "o-", ms=3,
               label=f"d = {int(d)}")
    a.axhline(1.0, color="k", lw=0.8)
    a.set_yscale("log")
    a.set_xlabel("rolling speed v [m/s]")
    a.set_ylabel("max |λ| (nontrivial) [-]")
    a.set_title("spoked runner, fast-spin branch")
    a.legend(fontsize=7, ncol=2)
    fig.suptitle("Body inertia and the stability of running (Seyfarth runner, "
                 "k = 20 kN/m, m = 80 kg, l0 = 1 m)", fontsize=11)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=DPI)
    return fig


def figure_spoked_study(out: Path, *, quick: bool = False) -> dict[str, Any]:
    """Run the study (small grids if ``quick``), write ``out/spoked_study.png`` and
    ``out/spoked_study.json``, and return the JSON dict."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = run_study(**grids(quick), progress=not quick, quick=quick)
    write_json(out / "spoked_study.json", study)
    fig = plot_study(study, out / "spoked_study.png")
    plt.close(fig)
    return study


# --- command line -------------------------------------------------------------------------
def speed_intervals(speeds: Sequence[float], grid: Sequence[float]) -> list[list[float]]:
    """Runs of consecutive grid speeds, as [first, last] pairs [m/s]."""
    grid = [float(v) for v in grid]
    idx = sorted(grid.index(float(v)) for v in speeds)
    runs: list[list[float]] = []
    for i in idx:
        if runs and i == runs[-1][2] + 1:
            runs[-1][1], runs[-1][2] = grid[i], i
        else:
            runs.append([grid[i], grid[i], i])
    return [[a, b] for a, b, _ in runs]


def table(study: dict[str, Any]) -> str:
    """A text summary: the band per r_g/l0, stable spoked (d, v), the family checks."""
    lines = [f"{'r_g/l0':>7} {'beta lo [deg]':>13} {'kind':>5} {'beta hi [deg]':>13} {'kind':>5}"
             f" {'lambda(68)':>10}"]
    for r in study["flywheel"]["rows"]:
        if "band_deg" not in r:
            lines.append(f"{r['r_g_over_l0']:7.3f} {'no stable gait on the grid':>40}")
            continue
        lam = r.get("lambda_at_68deg")
        lines.append(f"{r['r_g_over_l0']:7.3f} {r['band_deg'][0]:13.4f} {r['low']['kind']:>5} "
                     f"{r['band_deg'][1]:13.4f} {r['high']['kind']:>5} "
                     f"{'' if lam is None else f'{lam:10.4f}'}")
    grid = study["config"]["speeds_m_s"]
    for name, br in study["spoked"]["branches"].items():
        for q in br["per_d"]:
            runs = speed_intervals(q["stable_speeds"], grid)
            txt = ", ".join(f"{a:g}" if a == b else f"{a:g}-{b:g}" for a, b in runs) or "none"
            lines.append(f"spoked {name:4s} d = {q['d']:2d}: {q['gaits']:2d} gaits, stable at "
                         f"v = {txt} m/s")
    for c in study["family_checks"]:
        lines.append(f"family check {c['model']}: |gE J - gE| = {c['left_eigenvector_error']:.1e}, "
                     f"|J t - t| = {c['family_tangent_error']:.1e}, loss ratios "
                     f"{', '.join(f'{x:.2f}' for x in c['loss_ratio_2eps_over_eps'])}")
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt

    p = args._parser
    if not args.beta_range[0] < args.beta_range[1]:
        p.error(f"--beta-range must be LO HI with LO < HI, got {args.beta_range}")
    if not 2 <= args.d_range[0] <= args.d_range[1]:
        p.error(f"--d-range must be LO HI with 2 <= LO <= HI, got {args.d_range}")
    if not args.speed_range[0] < args.speed_range[1]:
        p.error(f"--speed-range must be LO HI with LO < HI, got {args.speed_range}")
    g = grids(args.quick, rg_max=args.rg_max, n_rg=args.n_rg, beta_range=args.beta_range,
              n_beta=args.n_beta, d_range=args.d_range, speed_range=args.speed_range,
              n_speed=args.n_speed)
    study = run_study(**g, workers=args.workers, progress=True, quick=args.quick)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "spoked_study.json", study)
    fig = plot_study(study, out / "spoked_study.png")
    plt.close(fig)
    print(table(study))
    print(f"wrote {out / 'spoked_study.json'}, {out / 'spoked_study.png'} "
          f"({study['wall_time_s']:.1f} s)")
    return 0


_rg_max = real_arg(0.0, 2.0, open_low=True, what="r_g/l0")
_beta = real_arg(0.0, 90.0, open_low=True, open_high=True, what="touchdown angle [deg]")
_spokes = real_arg(2.0, 64.0, what="spoke count")


def register_cli(subparsers: Any) -> None:
    """Add ``spoked-study`` to ``python -m slip_envs.analysis``."""
    p = subparsers.add_parser(
        "spoked-study", help="body inertia and running stability: flywheel SLIP and spoked runner",
        description="The stable touchdown-angle band of the flywheel SLIP against r_g/l0 at "
                    "the Seyfarth runner's energy (1 m apex at 5 m/s; r_g = 0 is SLIP's "
                    "66.3055-68.8536 deg), its edges located as fold/flip bifurcations, and "
                    "the passive spoked runner's stable gaits over spoke count d and rolling "
                    "speed. Writes spoked_study.json and spoked_study.png.")
    p.add_argument("--out", default="runs/analysis/spoked_study", help="output directory "
                   "(default runs/analysis/spoked_study)")
    p.add_argument("--quick", action="store_true", help="small grids (seconds; for tests)")
    p.add_argument("--rg-max", type=_rg_max, default=RG_MAX,
                   help=f"largest r_g/l0 [-] (default {RG_MAX:g})")
    p.add_argument("--n-rg", type=positive_int, default=N_RG,
                   help=f"r_g/l0 grid points (default {N_RG})")
    p.add_argument("--beta-range", type=_beta, nargs=2, metavar=("LO", "HI"),
                   default=BETA_RANGE_DEG, help="touchdown angle range [deg] (default "
                   f"{BETA_RANGE_DEG[0]:g} {BETA_RANGE_DEG[1]:g})")
    p.add_argument("--n-beta", type=positive_int, default=N_BETA,
                   help=f"touchdown angle grid points (default {N_BETA})")
    p.add_argument("--d-range", type=int, nargs=2, metavar=("LO", "HI"), default=D_RANGE,
                   help=f"spoke counts d [-] (default {D_RANGE[0]} {D_RANGE[1]})")
    p.add_argument("--speed-range", type=positive_float, nargs=2, metavar=("LO", "HI"),
                   default=SPEED_RANGE, help="rolling speed range [m/s] (default "
                   f"{SPEED_RANGE[0]:g} {SPEED_RANGE[1]:g})")
    p.add_argument("--n-speed", type=positive_int, default=N_SPEED,
                   help=f"rolling speed grid points (default {N_SPEED})")
    p.add_argument("--workers", type=positive_int, default=2,
                   help="processes of the stability maps (default 2)")
    p.set_defaults(func=_cmd, _parser=p)
