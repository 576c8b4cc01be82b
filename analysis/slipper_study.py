"""The source's stability study of SLIPPER, redone with exact gaits (notes §3.2).

**The source's configuration**, in its units (body mass m_b = 1, l0 = 1, touchdown speed
v = 1, so the SI numbers *are* the dimensionless ones): m_f = 0.37, r_c = 0.57,
I = 1.37 * 0.18^2, g~ = 0.2, beta = 66 deg, k~ = k l0^2 / (m_b v^2) from 7 to 11, and the
P law on the pitch rate, tau = -K (phi_dot - phi_dot_des), with gain K~ = 2.

**What the source did** (the source code, walkerModels SLIPPER/SLIPPER_fixedPointFinderMain.m,
findFixedPointsSLIPPER.m, oneStepSimulationSLIPPER.m): its touchdown section is the hip's
(the frame mass m_f's) velocity: speed 1 at angle delta below the horizontal, i.e. the
stance starts from l_dot = -cos(beta - delta), l theta_dot = sin(beta - delta). On a grid
of (k~, delta) it held delta and minimized, over (phi, phi_dot, phi_dot_des), the weighted
cost 3 (delta' - delta)^2 + 3 (1 - |v_hip'|)^2 + |(phi', phi_dot') - (phi, phi_dot)|^2 +
0.01 phi_dot_des^2 (the ' quantities at the next touchdown) with fminunc; a grid point was
accepted when the cost fell below 5e-4 and the duty factor exceeded 0.25. So phi_dot_des
was a free variable, the speed was penalized, not held, and an accepted point is a
near-fixed point: a band of neighbouring delta grid points is accepted around each gait.
Stability came from central differences (step 5e-3) of (delta', phi', phi_dot') over
(delta, phi, phi_dot), with the hip speed held at 1 and phi_dot_des fixed: the *reduced*
section. Its saved points are in ``_slipper_source_data`` (tools/extract_slipper_source.py).

**What this study does**: for every k~ it finds the *exact* periodic gaits (Newton on the
return map, scaled residual <= 1e-10) of

* ``slip`` — SLIP with the runner's total mass m_f + m_b and the same k, g: the r_c -> 0
  limit of SLIPPER (so its own relative stiffness is k~ / 1.37); ``slip_unit_mass``, SLIP of
  mass 1 (the source's SLIP units, k~ its own);
* ``slipper_passive`` — SLIPPER without hip torque (energy conserved);
* ``slipper_p`` — SLIPPER with the P law: (delta, phi, phi_dot) and phi_dot_des solved
  together so that every coordinate returns, at touchdown speed exactly 1;

on the touchdown section of the hip's velocity (the source's, the default) and of the
COM's velocity (for comparison; ``sections``). For every gait with duty factor > 0.25:
multipliers, max |lambda|, duty factor and running frequency (strides per unit time l0/v)
on the **full** section (speed, delta, phi, phi_dot), speed free, and on the **reduced**
one (the source's: the 3x3 block without the speed row and column, speed held at 1). On the
hip section at the source's configuration each P-law gait is set beside the source's saved
points at the same k~: its best (lowest cost) point, and its band of accepted points
interpolated at the exact delta*.

The reduced multipliers describe a runner whose touchdown speed is reset to 1 before every
stride. A gait stable on the reduced section but with a full-section multiplier outside
the unit circle keeps its posture and landing angle for a while, but its speed drifts away
geometrically unless something (the touchdown angle, the desired pitch rate) regulates it.

Run it as ``python -m slip_envs.analysis slipper-study --out DIR`` (slipper_study.json and
slipper_study.png). :func:`figure_slipper_bands` draws delta* against k~ over the source's
beta and g~ series (the ``figures`` command).
"""
from __future__ import annotations

import argparse
import bisect
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slip_envs.analysis._cli import (nonnegative_float, positive_float, positive_int,
                                     real_arg, touchdown_angle_deg, write_json)

# --- the source's configuration (docs/models.md "SLIPPER") --------------------------------
K_TILDE_RANGE = (7.0, 11.0)  #: k~ = k l0^2 / (m_b v^2) swept [-]
N_K = 16  #: k~ grid points [-] (the source's grid: 4 per unit of k~)
BETA_DEG = 66.0  #: touchdown angle from the ground [deg]
G_TILDE = 0.2  #: g l0 / v^2 [-]
GAIN_TILDE = 2.0  #: the P law's gain K / (m_b l0 v) [-]
DUTY_MIN = 0.25  #: gaits with a duty factor above this are reported [-]
TOL = 1e-10  #: Newton tolerance on the scaled residual [-]
SPEED = 1.0  #: touchdown speed of the source's units [l0 / (l0/v)]
SECTIONS = ("hip", "com")  #: touchdown sections: the hip's velocity (source), the COM's
#: starts of the reduced-section search: delta [rad] x phi [rad] x phi_dot [v/l0]
START_DELTA = (0.05, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6)
START_PHI = (0.0, 0.15, -3.0)
START_PHI_DOT = (0.0, 0.03)
#: a P-law start without a previous gait: delta, phi, phi_dot, phi_dot_des (the source's
#: gaits at beta = 66 deg have phi ~ 0, phi_dot ~ 0.014, phi_dot_des ~ -0.02)
P_LAW_START = (0.12, 0.0, 0.014, -0.02)
SAME_TOL = 1e-7  #: two fixed points closer than this (scaled) are the same [-]
FIG_SIZE = (12.0, 8.0)  #: figure size [inch]
MULT_AXIS = 1.6  #: half-width of the complex-plane panel [-]
#: the source's series (showFixedPointResultSLIPPER.m): beta at g~ = 0.2, g~ at 72 deg
BETA_SERIES = (66.0, 68.0, 70.0, 72.0, 74.0)  #: [deg]
G_SERIES = (0.12, 0.2, 0.28, 0.36, 0.44)  #: [-]
SERIES_G = 0.2  #: g~ of the beta series [-]
SERIES_BETA = 72.0  #: beta of the g~ series [deg]
QUICK_K_POINTS = 3  #: k~ points per configuration of the quick figure [-]
BANDS_FIG_SIZE = (13.0, 5.2)  #: [inch]


def _params(k_tilde: float, g_tilde: float, mode: str, gain_tilde: float):
    from slip_envs.models.slipper import SLIPPERParams

    return SLIPPERParams.source(k_tilde=k_tilde, g_tilde=g_tilde, hip_mode=mode,
                                hip_gain_tilde=gain_tilde,
                                pitch_rate_action=(mode == "p"))


def _c(z: Sequence[complex]) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in z]


def _sorted(lam: np.ndarray) -> np.ndarray:
    lam = np.asarray(lam, dtype=complex)
    return lam[np.argsort(-np.abs(lam), kind="stable")]


def _gait_record(fp_full, J_red: np.ndarray, stride, extra: dict[str, Any]) -> dict[str, Any]:
    """JSON-ready facts of one gait."""
    red = _sorted(np.linalg.eigvals(J_red))
    period = stride.t_stance + stride.t_flight
    rec = {
        "state_full": fp_full.state.tolist(),
        "action": fp_full.action.tolist(),
        "residual_full": float(fp_full.residual),
        "duty_factor": float(stride.duty_factor),
        "period": float(period),
        "frequency": float(1.0 / period),
        "t_stance": float(stride.t_stance),
        "t_flight": float(stride.t_flight),
        "full": {"multipliers": _c(_sorted(fp_full.multipliers)),
                 "trivial": [bool(t) for t in fp_full.trivial[np.argsort(
                     -np.abs(fp_full.multipliers), kind="stable")]],
                 "max_abs": float(fp_full.max_abs), "stable": bool(fp_full.stable)},
        "reduced": {"multipliers": _c(red), "max_abs": float(np.max(np.abs(red))),
                    "stable": bool(np.max(np.abs(red)) < 1.0)},
    }
    rec.update(extra)
    return rec


def _starts(previous: list[np.ndarray]) -> list[np.ndarray]:
    grid = [np.array([d, ph, w]) for d in START_DELTA for ph in START_PHI
            for w in START_PHI_DOT]
    return [np.asarray(p, dtype=float) for p in previous] + grid


# --- SLIP -------------------------------------------------------------------------------------
def slip_gaits(k_tilde: float, beta: float, g_tilde: float, mass: float,
               tol: float = TOL) -> list[dict[str, Any]]:
    """Periodic SLIP gaits at touchdown speed 1 (touchdown section, delta).

    Full section (speed, delta): touchdowns happen at the same height, so energy
    conservation gives speed' = speed and the Jacobian is [[1, 0], [d delta'/d speed,
    d delta'/d delta]]: the trivial 1 and the reduced multiplier. d delta'/d speed comes
    from central differences over the touchdown speed.
    """
    from slip_envs.analysis.fixed_points import find_fixed_points
    from slip_envs.analysis.linearize import FD_REL_STEP
    from slip_envs.models.slip import SLIPParams, SLIPTouchdown

    p = SLIPParams(m=mass, k=k_tilde, l0=1.0, g=g_tilde)  # k = k~ m_b v^2 / l0^2, m_b = v = 1
    model = SLIPTouchdown(p, speed=SPEED)
    starts = np.linspace(0.02, 1.2, 24).reshape(-1, 1)
    fps = find_fixed_points(model, starts, [beta], tol=tol)
    out = []
    for fp in fps:
        if not fp.converged:
            continue
        s = model.stride(fp.state, [beta])
        h = FD_REL_STEP * SPEED
        up = SLIPTouchdown(p, speed=SPEED + h).stride(fp.state, [beta]).state[0]
        dn = SLIPTouchdown(p, speed=SPEED - h).stride(fp.state, [beta]).state[0]
        d_dv = (up - dn) / (2 * h)
        lam_red = float(fp.jacobian[0, 0])
        J_full = np.array([[1.0, 0.0], [d_dv, lam_red]])
        out.append({
            "state_full": [SPEED, float(fp.state[0])], "action": [beta],
            "residual_full": float(fp.residual), "duty_factor": float(s.duty_factor),
            "period": float(s.period), "frequency": float(1.0 / s.period),
            "t_stance": float(s.t_stance), "t_flight": float(s.t_flight),
            "full": {"multipliers": _c(_sorted(np.linalg.eigvals(J_full))),
                     "trivial": [True, False] if abs(lam_red) <= 1.0 else [False, True],
                     "max_abs": abs(lam_red), "stable": abs(lam_red) < 1.0},
            "reduced": {"multipliers": _c([lam_red]), "max_abs": abs(lam_red),
                        "stable": abs(lam_red) < 1.0},
        })
    return out


# --- SLIPPER ------------------------------------------------------------------------------------
def slipper_passive_gaits(k_tilde: float, beta: float, g_tilde: float,
                          previous: list[np.ndarray], tol: float = TOL,
                          velocity: str = "hip"
                          ) -> tuple[list[dict[str, Any]], list[np.ndarray]]:
    """Passive SLIPPER (tau = 0): reduced-section fixed points at speed 1 are periodic
    gaits (energy conservation brings the speed back to 1, checked), then the full
    section's multipliers on the energy level."""
    from slip_envs.analysis.fixed_points import find_fixed_point, find_fixed_points
    from slip_envs.analysis.linearize import return_map_jacobian
    from slip_envs.models.slipper import SLIPPERTouchdown

    p = _params(k_tilde, g_tilde, "none", 0.0)
    red = SLIPPERTouchdown(p, speed=SPEED, velocity=velocity)
    full = SLIPPERTouchdown(p, speed=None, velocity=velocity)
    fps = find_fixed_points(red, _starts(previous), [beta], tol=tol)
    out, found = [], []
    for fp in fps:
        if not fp.converged:
            continue
        x = np.concatenate([[SPEED], fp.state])
        s = full.stride(x, [beta])
        if s.failure is not None:
            continue
        mismatch = abs(s.state[0] - SPEED)
        ff = find_fixed_point(full, x, [beta], energy=full.energy(x), tol=tol, max_iter=5)
        if not ff.converged:
            continue
        J_red = return_map_jacobian(red, fp.state, [beta])
        found.append(fp.state)
        out.append(_gait_record(ff, J_red, s, {"speed_mismatch": float(mismatch),
                                               "residual_reduced": float(fp.residual)}))
    return out, found


def slipper_p_gait(k_tilde: float, beta: float, g_tilde: float, gain_tilde: float,
                   guess: Sequence[float], tol: float = TOL,
                   velocity: str = "hip") -> dict[str, Any] | None:
    """The exact P-law gait nearest ``guess`` = (delta, phi, phi_dot, phi_dot_des), or None.

    (delta, phi, phi_dot) and phi_dot_des are solved on the full section with the touchdown
    speed held at 1 (every coordinate returns, speed included): the gait the source's
    optimizer approached."""
    from slip_envs.analysis.fixed_points import find_fixed_point
    from slip_envs.analysis.linearize import return_map_jacobian
    from slip_envs.models.slipper import SLIPPERTouchdown

    p = _params(k_tilde, g_tilde, "p", gain_tilde)
    red = SLIPPERTouchdown(p, speed=SPEED, velocity=velocity)
    full = SLIPPERTouchdown(p, speed=None, velocity=velocity)
    g = np.asarray(guess, dtype=float)
    ff = find_fixed_point(full, np.concatenate([[SPEED], g[:3]]), [beta, float(g[3])],
                          free_action=["phi_dot_des"], fixed=["speed"], tol=tol)
    if not ff.converged:
        return None
    s = full.stride(ff.state, ff.action)
    J_red = return_map_jacobian(red, ff.state[1:], ff.action)
    return _gait_record(ff, J_red, s, {"phi_dot_des": float(ff.action[1])})


def _gait_key(g: dict[str, Any]) -> np.ndarray:
    return np.array([*g["state_full"][1:], g["phi_dot_des"]])


def slipper_p_gaits(k_tilde: float, beta: float, g_tilde: float, gain_tilde: float,
                    guesses: list[np.ndarray], tol: float = TOL, velocity: str = "hip"
                    ) -> list[dict[str, Any]]:
    """The distinct exact P-law gaits reached from ``guesses`` (see :func:`slipper_p_gait`)."""
    gaits: list[dict[str, Any]] = []
    for g in guesses:
        gait = slipper_p_gait(k_tilde, beta, g_tilde, gain_tilde, g, tol, velocity)
        if gait is None:
            continue
        z = _gait_key(gait)
        if all(np.max(np.abs(z - _gait_key(q))) > SAME_TOL for q in gaits):
            gaits.append(gait)
    return gaits


# --- the source's saved points ---------------------------------------------------------------
def source_points(beta_deg: float, g_tilde: float, gain_tilde: float = GAIN_TILDE
                  ) -> list[dict[str, float]]:
    """The source's accepted grid points at (beta, g~, gain) (empty if it saved none).

    Each point: k_tilde, delta [rad], stable (reduced section), cost, max_abs (reduced),
    duty_factor, frequency [v/l0], phi [rad], phi_dot, phi_dot_des [v/l0]."""
    from slip_envs.analysis._slipper_source_data import FIELDS, FILES

    for d in FILES.values():
        if (abs(d["beta_deg"] - beta_deg) < 1e-6 and abs(d["g_tilde"] - g_tilde) < 1e-9
                and abs(d["gain"] - gain_tilde) < 1e-9):
            return [dict(zip(FIELDS, row)) for row in d["points"]]
    return []


def source_comparison(gait: dict[str, Any], k_tilde: float,
                      points: list[dict[str, float]]) -> dict[str, Any] | None:
    """The source's numbers at this k~ beside an exact gait: its best (lowest-cost) stable
    point, and its band of accepted stable points interpolated (linearly in delta) at the
    gait's delta*. None where the source saved no stable point at this k~."""
    band = sorted((q for q in points if q["stable"] and abs(q["k_tilde"] - k_tilde) < 1e-4),
                  key=lambda q: q["delta"])
    if not band:
        return None
    best = min(band, key=lambda q: q["cost"])
    delta = gait["state_full"][1]
    out: dict[str, Any] = {
        "band_delta": [band[0]["delta"], band[-1]["delta"]],
        "best": {key: best[key] for key in ("delta", "cost", "duty_factor", "frequency",
                                            "max_abs", "phi", "phi_dot", "phi_dot_des")},
        "at_delta": None,
    }
    deltas = [q["delta"] for q in band]
    i = bisect.bisect_left(deltas, delta)
    if 0 < i < len(band):
        a, b = band[i - 1], band[i]
        w = (delta - a["delta"]) / (b["delta"] - a["delta"])
        out["at_delta"] = {key: (1.0 - w) * a[key] + w * b[key]
                           for key in ("duty_factor", "frequency", "max_abs")}
    return out


# --- the study -----------------------------------------------------------------------------------
def run_study(k_values: Sequence[float] | None = None, beta_deg: float = BETA_DEG,
              g_tilde: float = G_TILDE, gain_tilde: float = GAIN_TILDE,
              duty_min: float = DUTY_MIN, tol: float = TOL,
              sections: Sequence[str] = SECTIONS, progress: bool = False) -> dict[str, Any]:
    """Gaits, multipliers, duty factors and frequencies over k~ (module docstring).

    ``sections``: the touchdown sections to study, "hip" (the source's) and/or "com"; the
    first is the study's main one (summary, figure). ``progress``: a progress bar on stderr.
    """
    from slip_envs._extras import progress_bar
    from slip_envs.models.slipper import SOURCE_FRAME_MASS_RATIO

    sections = tuple(sections)
    if not sections or any(s not in SECTIONS for s in sections):
        raise ValueError(f"sections must be a non-empty subset of {SECTIONS}, got {sections}")
    ks = (np.linspace(*K_TILDE_RANGE, N_K) if k_values is None
          else np.asarray(k_values, dtype=float))
    beta = math.radians(beta_deg)
    total = 1.0 + SOURCE_FRAME_MASS_RATIO
    src = source_points(beta_deg, g_tilde, gain_tilde)
    t0 = time.perf_counter()
    bar = progress_bar(len(ks), "slipper-study", "k~") if progress else None
    rows = []
    prev_passive: dict[str, list[np.ndarray]] = {s: [] for s in sections}
    prev_p: dict[str, list[np.ndarray]] = {s: [] for s in sections}
    for k in ks:
        k = float(k)
        row: dict[str, Any] = {"k_tilde": k}
        for name, mass in (("slip", total), ("slip_unit_mass", 1.0)):
            gaits = slip_gaits(k, beta, g_tilde, mass, tol)
            row[name] = [g for g in gaits if g["duty_factor"] > duty_min]
            row[name + "_excluded_low_duty"] = sum(g["duty_factor"] <= duty_min for g in gaits)
        for sec in sections:
            passive, prev_passive[sec] = slipper_passive_gaits(k, beta, g_tilde,
                                                               prev_passive[sec], tol, sec)
            guesses = list(prev_p[sec]) or [np.array(P_LAW_START)]
            pgaits = slipper_p_gaits(k, beta, g_tilde, gain_tilde, guesses, tol, sec)
            prev_p[sec] = [_gait_key(g) for g in pgaits] or prev_p[sec]
            if sec == "hip":
                for g in pgaits:
                    g["source"] = source_comparison(g, k, src)
            part = {}
            for name, gaits in (("slipper_passive", passive), ("slipper_p", pgaits)):
                part[name] = [g for g in gaits if g["duty_factor"] > duty_min]
                part[name + "_excluded_low_duty"] = sum(g["duty_factor"] <= duty_min
                                                        for g in gaits)
            row[sec] = part
        rows.append(row)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {
        "config": {"units": "source (m_b = 1, l0 = 1, touchdown speed 1)",
                   "m_f": SOURCE_FRAME_MASS_RATIO, "m_b": 1.0, "r_c": 0.57,
                   "I": total * 0.18 ** 2, "g_tilde": g_tilde, "beta_deg": beta_deg,
                   "gain_tilde": gain_tilde, "duty_min": duty_min, "tol": tol,
                   "k_tilde": ks.tolist(), "sections": list(sections),
                   "hip": "touchdown section of the hip's (m_f's) velocity, the source's",
                   "com": "touchdown section of the COM's velocity",
                   "slip": "SLIP of mass m_f + m_b, same k and g (the r_c -> 0 limit)",
                   "slip_unit_mass": "SLIP of mass 1 (its own k~ = k)",
                   "frequency": "strides per unit time l0/v (1/period)",
                   "source": "the source's saved points at this k~ (hip section, P law): "
                             "best = lowest cost; at_delta = its accepted band "
                             "interpolated at delta*" if src else None},
        "rows": rows,
        "summary": summarize(rows, sections),
        "wall_time_s": time.perf_counter() - t0,
    }


def _series(row: dict[str, Any], key: str, section: str) -> list[dict[str, Any]]:
    return row[key] if key.startswith("slip") and not key.startswith("slipper") \
        else row[section][key]


MODELS = ("slip", "slip_unit_mass", "slipper_passive", "slipper_p")


def summarize(rows: list[dict[str, Any]], sections: Sequence[str] = SECTIONS
              ) -> dict[str, Any]:
    """Per model (and section): k~ where a gait is stable on the full / reduced section,
    and where the two sections disagree."""
    out: dict[str, Any] = {}
    for name in MODELS:
        for sec in (sections if name.startswith("slipper") else (sections[0],)):
            full_st, red_st, disagree, n = [], [], [], 0
            for r in rows:
                for g in _series(r, name, sec):
                    n += 1
                    if g["full"]["stable"]:
                        full_st.append(r["k_tilde"])
                    if g["reduced"]["stable"]:
                        red_st.append(r["k_tilde"])
                    if g["full"]["stable"] != g["reduced"]["stable"]:
                        disagree.append(r["k_tilde"])
            label = name if not name.startswith("slipper") else f"{name} ({sec})"
            out[label] = {"gaits": n, "stable_full_k": sorted(set(full_st)),
                          "stable_reduced_k": sorted(set(red_st)),
                          "sections_disagree_k": sorted(set(disagree))}
    return out


# --- outputs -------------------------------------------------------------------------
SERIES = (  # (model key, label, colour)
    ("slip", "SLIP (m = m_f + m_b)", "k"),
    ("slip_unit_mass", "SLIP (m = 1)", "0.6"),
    ("slipper_passive", "SLIPPER passive", "tab:blue"),
    ("slipper_p", "SLIPPER P law (φ̇_des solved)", "tab:red"),
)
K_LABEL = "k̃ = k l0² / (m_b v²) [-]"


def plot_study(study: dict[str, Any], path: str | Path | None = None):
    """max|lambda| (full and reduced), duty factor, frequency vs k~, and multipliers, on
    the study's main section."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sec = study["config"]["sections"][0]
    fig, ax = plt.subplots(2, 2, figsize=FIG_SIZE)
    rows = study["rows"]
    for key, label, colour in SERIES:
        ks, full, red, duty, freq = [], [], [], [], []
        for r in rows:
            for g in _series(r, key, sec):
                ks.append(r["k_tilde"])
                full.append(g["full"]["max_abs"])
                red.append(g["reduced"]["max_abs"])
                duty.append(g["duty_factor"])
                freq.append(g["frequency"])
        if not ks:
            continue
        ax[0, 0].plot(ks, full, "o", color=colour, label=f"{label}, full")
        ax[0, 0].plot(ks, red, "x", color=colour, ms=7, label=f"{label}, reduced")
        ax[0, 1].plot(ks, duty, "o", color=colour, label=label)
        ax[1, 0].plot(ks, freq, "o", color=colour, label=label)
    src = [(r["k_tilde"], g["source"]["best"]) for r in rows
           for g in r.get("hip", {}).get("slipper_p", []) if g.get("source")]
    if src and sec == "hip":
        kk = [k for k, _ in src]
        ax[0, 0].plot(kk, [b["max_abs"] for _, b in src], "+", color="tab:green", ms=9,
                      label="source's best point, reduced")
        ax[0, 1].plot(kk, [b["duty_factor"] for _, b in src], "+", color="tab:green", ms=9,
                      label="source's best point")
        ax[1, 0].plot(kk, [b["frequency"] for _, b in src], "+", color="tab:green", ms=9,
                      label="source's best point")
    ax[0, 0].axhline(1.0, color="0.3", lw=0.8, ls="--")
    ax[0, 0].set_yscale("log")
    ax[0, 0].set_ylabel("max |λ| (nontrivial) [-]")
    ax[0, 0].set_title("stability: full section (o) vs reduced, speed held (x)")
    ax[0, 1].axhline(study["config"]["duty_min"], color="0.3", lw=0.8, ls="--")
    ax[0, 1].set_ylabel("duty factor [-]")
    ax[0, 1].set_title(f"duty factor (> {study['config']['duty_min']:g} reported)")
    ax[1, 0].set_ylabel("running frequency f [v / l0]")
    ax[1, 0].set_title("stride frequency")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_xlabel(K_LABEL)
        a.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    t = np.linspace(0, 2 * np.pi, 361)
    a = ax[1, 1]
    a.plot(np.cos(t), np.sin(t), "k-", lw=0.8)
    for key, marker in (("slipper_p", "o"), ("slipper_passive", "s")):
        for r in rows:
            for g in _series(r, key, sec):
                f = np.array(g["full"]["multipliers"])
                triv = np.array(g["full"]["trivial"], bool)
                rd = np.array(g["reduced"]["multipliers"])
                a.plot(f[~triv, 0], f[~triv, 1], marker, color="tab:red", ms=4, alpha=0.6)
                a.plot(rd[:, 0], rd[:, 1], marker, mfc="none", color="tab:blue", ms=5,
                       alpha=0.6)
    a.set_xlim(-MULT_AXIS, MULT_AXIS)
    a.set_ylim(-MULT_AXIS, MULT_AXIS)
    a.text(0.02, 0.02, f"axes clipped at ±{MULT_AXIS:g} (see max |λ| panel)",
           transform=a.transAxes, fontsize=6)
    a.plot([], [], "o", color="tab:red", label="full (P law: o, passive: s)")
    a.plot([], [], "o", mfc="none", color="tab:blue", label="reduced")
    a.set_aspect("equal")
    a.set_xlabel("Re λ [-]")
    a.set_ylabel("Im λ [-]")
    a.set_title(f"SLIPPER multipliers, all k̃ ({sec} section)")
    a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    cfg = study["config"]
    fig.suptitle(f"SLIPPER vs SLIP, source units, {sec} section: β = {cfg['beta_deg']:g}°, "
                 f"g̃ = {cfg['g_tilde']:g}, K̃ = {cfg['gain_tilde']:g}", fontsize=10)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def _cell(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return format(v, fmt)


TABLE_HEADER = ("k~ [-]", "section", "model", "delta* [rad]", "phi_dot_des* [v/l0]", "duty",
                "f [v/l0]", "max|lambda| full", "max|lambda| reduced", "stable full/reduced",
                "source duty", "source f [v/l0]", "source max|lambda|")


def table(study: dict[str, Any]) -> str:
    """The study as a text table (the analysis commands' style; blank where not defined).
    The source's columns: its band interpolated at delta*, else its best point."""
    rows = []
    for r in study["rows"]:
        for sec in study["config"]["sections"]:
            for key, _, _ in SERIES:
                if key.startswith("slip_") or key == "slip":
                    if sec != study["config"]["sections"][0]:
                        continue
                    gaits, where = r[key], ""
                else:
                    gaits, where = r[sec][key], sec
                for g in gaits:
                    flags = "/".join("yes" if g[s]["stable"] else "no"
                                     for s in ("full", "reduced"))
                    src = g.get("source") or {}
                    ref = src.get("at_delta") or src.get("best") or {}
                    delta = g["state_full"][1]
                    rows.append([_cell(r["k_tilde"], ".3f"), where, key, _cell(delta, ".4f"),
                                 _cell(g.get("phi_dot_des"), ".5f"),
                                 _cell(g["duty_factor"], ".4f"), _cell(g["frequency"], ".4f"),
                                 _cell(g["full"]["max_abs"], ".4f"),
                                 _cell(g["reduced"]["max_abs"], ".4f"), flags,
                                 _cell(ref.get("duty_factor"), ".4f"),
                                 _cell(ref.get("frequency"), ".4f"),
                                 _cell(ref.get("max_abs"), ".4f")])
    cells = [list(TABLE_HEADER)] + rows
    widths = [max(len(c[i]) for c in cells) for i in range(len(TABLE_HEADER))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# --- the figure of the figures command -----------------------------------------------------------
def _band_configs() -> list[tuple[str, float, float]]:
    return ([("beta", b, SERIES_G) for b in BETA_SERIES]
            + [("g_tilde", SERIES_BETA, g) for g in G_SERIES])


def _k_grid(beta_deg: float, g_tilde: float, quick: bool) -> list[float]:
    """The source's k~ grid of this configuration (or around where its gaits are)."""
    from slip_envs.analysis._slipper_source_data import FILES

    grid: list[float] = []
    for d in FILES.values():
        if abs(d["beta_deg"] - beta_deg) < 1e-6 and abs(d["g_tilde"] - g_tilde) < 1e-9:
            grid = list(d["k_grid"])
            break
    if not grid:
        grid = list(np.linspace(*K_TILDE_RANGE, N_K))
    if quick:
        idx = np.linspace(0, len(grid) - 1, QUICK_K_POINTS + 2).round().astype(int)[1:-1]
        grid = [grid[i] for i in idx]
    return grid


def band_data(quick: bool = False, tol: float = TOL, progress: bool = False
              ) -> dict[str, Any]:
    """The numbers of :func:`figure_slipper_bands`: for every configuration of the source's
    beta series (g~ = 0.2) and g~ series (beta = 72 deg), the exact P-law gaits on the hip
    section over k~ (continued along k~ from the source's best point or the previous gait)
    with their reduced- and full-section verdicts, and the source's saved points beside
    them."""
    from slip_envs._extras import progress_bar

    configs = _band_configs()
    t0 = time.perf_counter()
    bar = progress_bar(len(configs), "slipper bands", "configuration") if progress else None
    out: dict[str, Any] = {"section": "hip", "gain_tilde": GAIN_TILDE, "duty_min": DUTY_MIN,
                           "units": "source (m_b = 1, l0 = 1, touchdown speed 1)",
                           "k_tilde": "k l0^2 / (m_b v^2)", "configurations": []}
    for series, beta_deg, g_tilde in configs:
        beta = math.radians(beta_deg)
        src = source_points(beta_deg, g_tilde)
        gaits = []
        prev: list[np.ndarray] = []
        for k in _k_grid(beta_deg, g_tilde, quick):
            guesses = list(prev)
            at_k = [q for q in src if q["stable"] and abs(q["k_tilde"] - k) < 1e-4]
            if at_k:
                b = min(at_k, key=lambda q: q["cost"])
                guesses.append(np.array([b["delta"], b["phi"], b["phi_dot"],
                                         b["phi_dot_des"]]))
            if not guesses:
                guesses = [np.array(P_LAW_START)]
            found = slipper_p_gaits(k, beta, g_tilde, GAIN_TILDE, guesses, tol, "hip")
            found = [g for g in found if g["duty_factor"] > DUTY_MIN]
            prev = [_gait_key(g) for g in found] or prev
            for g in found:
                cmp_ = source_comparison(g, k, src)
                gaits.append({"k_tilde": k, "delta": g["state_full"][1],
                              "phi": g["state_full"][2], "phi_dot": g["state_full"][3],
                              "phi_dot_des": g["phi_dot_des"],
                              "duty_factor": g["duty_factor"], "frequency": g["frequency"],
                              "max_abs_reduced": g["reduced"]["max_abs"],
                              "max_abs_full": g["full"]["max_abs"],
                              "stable_reduced": g["reduced"]["stable"],
                              "stable_full": g["full"]["stable"], "source": cmp_})
        out["configurations"].append({
            "series": series, "beta_deg": beta_deg, "g_tilde": g_tilde, "gaits": gaits,
            "source_points": [{key: q[key] for key in ("k_tilde", "delta", "stable",
                                                       "cost", "max_abs", "duty_factor",
                                                       "frequency")} for q in src]})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    out["quick"] = bool(quick)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def figure_slipper_bands(out: Path, *, quick: bool = False) -> dict:
    """SLIPPER under the source's P law: delta* bands against k~ for beta from 66 to 74 deg
    (g~ = 0.2) and for g~ from 0.12 to 0.44 (beta = 72 deg), with the reduced and the
    full-section verdicts.

    Draws our exact gaits (hip section, touchdown speed 1, phi_dot_des solved; filled
    markers: stable on the reduced section, the source's verdict; a ring around them:
    stable on the full section too) over the source's accepted stable grid points (pale
    squares). Writes ``out/slipper_bands.png`` and ``out/slipper_bands.json`` (the numbers
    behind it, the source's saved points side by side: :func:`band_data`) and returns the
    JSON dict. ``quick=True``: QUICK_K_POINTS k~ per configuration (for tests).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = band_data(quick=quick)
    fig, axes = plt.subplots(1, 2, figsize=BANDS_FIG_SIZE)
    cmap = plt.get_cmap("viridis")
    for ax, series, title, fmt in (
            (axes[0], "beta", f"β series at g̃ = {SERIES_G:g}", "β = {beta_deg:g}°"),
            (axes[1], "g_tilde", f"g̃ series at β = {SERIES_BETA:g}°", "g̃ = {g_tilde:g}")):
        confs = [c for c in data["configurations"] if c["series"] == series]
        for i, c in enumerate(confs):
            colour = cmap(i / max(1, len(confs) - 1) * 0.9)
            label = fmt.format(**c)
            sp = [q for q in c["source_points"] if q["stable"]]
            ax.plot([q["k_tilde"] for q in sp], [q["delta"] for q in sp], "s", ms=4,
                    color=colour, alpha=0.25, mec="none")
            gs = sorted(c["gaits"], key=lambda g: g["k_tilde"])
            ks = [g["k_tilde"] for g in gs]
            ds = [g["delta"] for g in gs]
            ax.plot(ks, ds, "-", color=colour, lw=1.0, label=label)
            red = [g for g in gs if g["stable_reduced"]]
            unst = [g for g in gs if not g["stable_reduced"]]
            full = [g for g in gs if g["stable_full"]]
            ax.plot([g["k_tilde"] for g in red], [g["delta"] for g in red], "o", ms=5,
                    color=colour)
            ax.plot([g["k_tilde"] for g in unst], [g["delta"] for g in unst], "o", ms=5,
                    mfc="white", color=colour)
            ax.plot([g["k_tilde"] for g in full], [g["delta"] for g in full], "o", ms=10,
                    mfc="none", color="k")
        full_abs = [g["max_abs_full"] for c in confs for g in c["gaits"]]
        if full_abs:
            n_st = sum(g["stable_full"] for c in confs for g in c["gaits"])
            title += (f"\nfull section: max |λ| from {min(full_abs):.3f} to "
                      f"{max(full_abs):.3f} ({n_st} of {len(full_abs)} gaits stable)")
        ax.set_xlabel(K_LABEL)
        ax.set_ylabel("δ* [rad] (hip velocity below horizontal at touchdown)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, lw=0.3)
        handles, labels = ax.get_legend_handles_labels()
        handles += [plt.Line2D([], [], ls="", marker="o", color="0.3"),
                    plt.Line2D([], [], ls="", marker="o", mfc="white", color="0.3"),
                    plt.Line2D([], [], ls="", marker="o", ms=10, mfc="none", color="k"),
                    plt.Line2D([], [], ls="", marker="s", color="0.3", alpha=0.25)]
        labels += ["stable, reduced section", "unstable, reduced section",
                   "stable, full section", "source: accepted stable points"]
        ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle("SLIPPER under the source's P law (K̃ = 2): δ* of the exact gaits at "
                 "touchdown speed 1 (hip section), duty factor > 0.25", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "slipper_bands.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_json(out / "slipper_bands.json", data)
    return data


# --- command line -----------------------------------------------------------------------------
def _cmd(args: argparse.Namespace) -> int:
    lo, hi = args.k_range
    if not (0 < lo < hi):
        args._parser.error(f"--k-range must be 0 < LO < HI, got {[lo, hi]}")
    sections = (args.section,) + tuple(s for s in SECTIONS if s != args.section)
    study = run_study(np.linspace(lo, hi, args.n_k), beta_deg=args.beta,
                      g_tilde=args.g_tilde, gain_tilde=args.gain, duty_min=args.duty_min,
                      sections=sections, progress=not args.no_progress)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "slipper_study.json", study)
    fig = plot_study(study, out / "slipper_study.png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    print(table(study))
    for name, s in study["summary"].items():
        print(f"{name}: {s['gaits']} gaits; stable (full) at k~ {s['stable_full_k']}; "
              f"stable (reduced) at k~ {s['stable_reduced_k']}; sections disagree at "
              f"k~ {s['sections_disagree_k']}")
    print(f"wrote {out / 'slipper_study.json'}, {out / 'slipper_study.png'} "
          f"({study['wall_time_s']:.1f} s)")
    return 0


_duty_min = real_arg(0.0, 1.0, open_high=True, what="duty factor")


def register_cli(subparsers: Any) -> None:
    """Add ``slipper-study`` to ``python -m slip_envs.analysis``."""
    p = subparsers.add_parser(
        "slipper-study", help="the source's SLIPPER vs SLIP stability study over k~",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Exact periodic gaits of SLIPPER (passive and with the P law on the "
                    "pitch rate) and SLIP over k~ at the source's configuration, on the "
                    "touchdown section of the hip's velocity (the source's) and of the "
                    "COM's; multipliers on the full section (speed free) and the source's "
                    "reduced one (speed held at 1), duty factor, running frequency, and the "
                    "source's saved numbers beside them. Writes slipper_study.json and "
                    "slipper_study.png. Units: the source's (m_b = 1, l0 = 1, v = 1).")
    p.add_argument("--out", default="runs/analysis/slipper_study", help="output directory")
    p.add_argument("--k-range", type=positive_float, nargs=2, metavar=("LO", "HI"),
                   default=K_TILDE_RANGE, help="k~ = k l0^2 / (m_b v^2) range [-]")
    p.add_argument("--n-k", type=positive_int, default=N_K, help="k~ grid points")
    p.add_argument("--beta", type=touchdown_angle_deg, default=BETA_DEG,
                   help="touchdown angle from the ground [deg]")
    p.add_argument("--g-tilde", type=positive_float, default=G_TILDE,
                   help="g~ = g l0 / v^2 [-]")
    p.add_argument("--gain", type=nonnegative_float, default=GAIN_TILDE,
                   help="P gain K~ = K / (m_b l0 v) [-]")
    p.add_argument("--duty-min", type=_duty_min, default=DUTY_MIN,
                   help="report gaits with a larger duty factor [-]")
    p.add_argument("--section", choices=SECTIONS, default="hip",
                   help="the main touchdown section (both are reported): the hip's "
                        "velocity (the source's) or the COM's")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd, _parser=p)
