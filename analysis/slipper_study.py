"""The source's stability study of SLIPPER against SLIP (notes §3.2, MODELS.md "SLIPPER").

Configuration (the source's units: body mass m_b = 1, l0 = 1, touchdown speed v = 1, so
the SI numbers below *are* the dimensionless ones): m_f = 0.37, r_c = 0.57,
I = 1.37 * 0.18^2, g~ = 0.2, beta = 66 deg, k~ = k l0^2 / (m_b v^2) from 7 to 11, and the
P law on the pitch rate with gain K~ = 2. For every k~ we find the *exact* periodic gaits
(Newton on the return map, scaled residual <= 1e-10, never the minimum of a weighted
cost) of

* ``slip`` — SLIP with the runner's total mass m_f + m_b and the same k, g: the r_c -> 0
  limit of SLIPPER (so its own relative stiffness is k~ / 1.37). For reference also
  ``slip_unit_mass``, SLIP of mass 1 (the source's SLIP units, k~ its own).
* ``slipper_passive`` — SLIPPER without hip torque (energy conserved).
* ``slipper_p`` — SLIPPER with the P law tau = -K (phi_dot - phi_dot_des). With
  phi_dot_des = 0 the law only dissipates on average and no gait exists at touchdown
  speed 1 (Newton with the speed free runs off to speeds ~1000 and grazing landings), so
  phi_dot_des is solved for together with the gait, at touchdown speed exactly 1.
* ``slipper_p_source_points`` — what the source's reduced section finds for the P law
  with phi_dot_des = 0: fixed points of (delta, phi, phi_dot) at speed 1 whose *next*
  touchdown speed is not 1 (reported as ``speed_mismatch``): these are not periodic gaits.

For every gait with duty factor > 0.25: multipliers, max |lambda|, duty factor and
running frequency (strides per unit time l0 / v), on two sections:

* **full** touchdown section (speed, delta, phi, phi_dot), speed free: the return map of
  the runner as it is. With energy conserved one multiplier is the trivial 1 (the energy
  direction) and max |lambda| is over the others.
* **reduced** (the source's): (delta, phi, phi_dot) with the touchdown speed *held* at 1,
  i.e. the 3x3 block of the full Jacobian without the speed row and column.

The reduced multipliers describe a runner whose touchdown speed is reset to 1 before
every stride. They differ from the full ones whenever the other coordinates feed the
speed (and the speed feeds them back); a gait stable on the reduced section but with a
full-section multiplier outside the unit circle keeps its posture and landing angle for
a while but its speed drifts away geometrically, stride by stride, unless something
(the touchdown angle, the desired pitch rate) regulates the speed.

Run it as ``python -m slip_envs.analysis slipper-study --out DIR`` (writes slipper_study.json and
slipper_study.png).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slip_envs.analysis._cli import (jsonable, nonnegative_float, positive_float, positive_int, real_arg,
                           touchdown_angle_deg)

# --- the source's configuration (MODELS.md "SLIPPER") --------------------------------------
K_TILDE_RANGE = (7.0, 11.0)  #: k~ = k l0^2 / (m_b v^2) swept [-]
N_K = 17  #: k~ grid points [-]
BETA_DEG = 66.0  #: touchdown angle from the ground [deg]
G_TILDE = 0.2  #: g l0 / v^2 [-]
GAIN_TILDE = 2.0  #: the P law's gain K / (m_b l0 v) [-]
DUTY_MIN = 0.25  #: gaits with a duty factor above this are reported [-]
TOL = 1e-10  #: Newton tolerance on the scaled residual [-]
SPEED = 1.0  #: touchdown speed of the source's units [l0 / (l0/v)]
#: starts of the reduced-section search: delta [rad] x phi [rad] x phi_dot [v/l0]
START_DELTA = (0.05, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6)
START_PHI = (0.0, 0.15, -3.0)
START_PHI_DOT = (0.0, 0.03)
SAME_TOL = 1e-7  #: two fixed points closer than this (scaled) are the same [-]
FIG_SIZE = (12.0, 8.0)  #: figure size [inch]
MULT_AXIS = 1.6  #: half-width of the complex-plane panel [-]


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


def _dedupe(points: list[np.ndarray]) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for p in points:
        if all(np.max(np.abs(p - q)) / max(1.0, float(np.max(np.abs(q)))) > SAME_TOL
               for q in out):
            out.append(p)
    return out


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
                          previous: list[np.ndarray], tol: float = TOL
                          ) -> tuple[list[dict[str, Any]], list[np.ndarray]]:
    """Passive SLIPPER (tau = 0): reduced-section fixed points at speed 1 are periodic
    gaits (energy conservation brings the speed back to 1, checked), then the full
    section's multipliers on the energy level."""
    from slip_envs.analysis.fixed_points import find_fixed_point, find_fixed_points
    from slip_envs.analysis.linearize import return_map_jacobian
    from slip_envs.models.slipper import SLIPPERTouchdown

    p = _params(k_tilde, g_tilde, "none", 0.0)
    red = SLIPPERTouchdown(p, speed=SPEED)
    full = SLIPPERTouchdown(p, speed=None)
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


def slipper_p_gaits(k_tilde: float, beta: float, g_tilde: float, gain_tilde: float,
                    previous: list[np.ndarray], tol: float = TOL
                    ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[np.ndarray]]:
    """SLIPPER with the P law. Returns (gaits, source-style points, states found).

    Source-style points: reduced-section fixed points with phi_dot_des = 0 (their next
    touchdown speed is not 1). Gaits: (delta, phi, phi_dot, phi_dot_des) solved on the
    full section with the speed held at 1 as an unknown-free coordinate, i.e. every
    coordinate (speed included) returns to its value.
    """
    from slip_envs.analysis.fixed_points import find_fixed_point, find_fixed_points
    from slip_envs.analysis.linearize import return_map_jacobian
    from slip_envs.models.slipper import SLIPPERTouchdown

    p = _params(k_tilde, g_tilde, "p", gain_tilde)
    red = SLIPPERTouchdown(p, speed=SPEED)
    full = SLIPPERTouchdown(p, speed=None)
    src_fps = find_fixed_points(red, _starts([q[:3] for q in previous]), [beta, 0.0], tol=tol)
    source_points = []
    guesses = [np.asarray(q, dtype=float) for q in previous]
    for fp in src_fps:
        if not fp.converged:
            continue
        s = red.stride(fp.state, fp.action)
        if s.failure is not None:
            continue
        J_red = return_map_jacobian(red, fp.state, fp.action)
        lam = _sorted(np.linalg.eigvals(J_red))
        source_points.append({
            "state_reduced": fp.state.tolist(), "residual_reduced": float(fp.residual),
            "speed_next": float(s.info["speed"]),
            "speed_mismatch": float(abs(s.info["speed"] - SPEED)),
            "duty_factor": float(s.duty_factor), "frequency": float(1.0 / s.period),
            "reduced": {"multipliers": _c(lam), "max_abs": float(np.max(np.abs(lam))),
                        "stable": bool(np.max(np.abs(lam)) < 1.0)}})
        guesses.append(np.concatenate([fp.state, [0.0]]))
    gaits, found = [], []
    for g in guesses:
        x0 = np.concatenate([[SPEED], g[:3]])
        ff = find_fixed_point(full, x0, [beta, float(g[3])], free_action=["phi_dot_des"],
                              fixed=["speed"], tol=tol)
        if not ff.converged:
            continue
        z = np.concatenate([ff.state[1:], [ff.action[1]]])
        if not all(np.max(np.abs(z - q)) > SAME_TOL for q in found):
            continue
        s = full.stride(ff.state, ff.action)
        J_red = return_map_jacobian(red, ff.state[1:], ff.action)
        found.append(z)
        gaits.append(_gait_record(ff, J_red, s, {"phi_dot_des": float(ff.action[1])}))
    return gaits, source_points, found


# --- the study -----------------------------------------------------------------------------------
def run_study(k_values: Sequence[float] | None = None, beta_deg: float = BETA_DEG,
              g_tilde: float = G_TILDE, gain_tilde: float = GAIN_TILDE,
              duty_min: float = DUTY_MIN, tol: float = TOL) -> dict[str, Any]:
    """Gaits, multipliers, duty factors and frequencies over k~ (module docstring)."""
    from slip_envs.models.slipper import SOURCE_FRAME_MASS_RATIO

    ks = (np.linspace(*K_TILDE_RANGE, N_K) if k_values is None
          else np.asarray(k_values, dtype=float))
    beta = math.radians(beta_deg)
    total = 1.0 + SOURCE_FRAME_MASS_RATIO
    t0 = time.perf_counter()
    rows = []
    prev_passive: list[np.ndarray] = []
    prev_p: list[np.ndarray] = []
    for k in ks:
        k = float(k)
        slip = [g for g in slip_gaits(k, beta, g_tilde, total, tol)]
        slip_unit = [g for g in slip_gaits(k, beta, g_tilde, 1.0, tol)]
        passive, prev_passive = slipper_passive_gaits(k, beta, g_tilde, prev_passive, tol)
        pgaits, src, found = slipper_p_gaits(k, beta, g_tilde, gain_tilde, prev_p, tol)
        prev_p = found or prev_p
        row = {"k_tilde": k}
        for name, gaits in (("slip", slip), ("slip_unit_mass", slip_unit),
                            ("slipper_passive", passive), ("slipper_p", pgaits)):
            row[name] = [g for g in gaits if g["duty_factor"] > duty_min]
            row[name + "_excluded_low_duty"] = sum(g["duty_factor"] <= duty_min for g in gaits)
        row["slipper_p_source_points"] = src
        rows.append(row)
    return {
        "config": {"units": "source (m_b = 1, l0 = 1, touchdown speed 1)",
                   "m_f": SOURCE_FRAME_MASS_RATIO, "m_b": 1.0, "r_c": 0.57,
                   "I": total * 0.18 ** 2, "g_tilde": g_tilde, "beta_deg": beta_deg,
                   "gain_tilde": gain_tilde, "duty_min": duty_min, "tol": tol,
                   "k_tilde": ks.tolist(),
                   "slip": "SLIP of mass m_f + m_b, same k and g (the r_c -> 0 limit)",
                   "slip_unit_mass": "SLIP of mass 1 (its own k~ = k)",
                   "frequency": "strides per unit time l0/v (1/period)"},
        "rows": rows,
        "summary": summarize(rows),
        "wall_time_s": time.perf_counter() - t0,
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per model: k~ where a gait is stable on the full / reduced section, and where the
    two sections disagree."""
    out: dict[str, Any] = {}
    for name in ("slip", "slip_unit_mass", "slipper_passive", "slipper_p"):
        full_st, red_st, disagree, n = [], [], [], 0
        for r in rows:
            for g in r[name]:
                n += 1
                if g["full"]["stable"]:
                    full_st.append(r["k_tilde"])
                if g["reduced"]["stable"]:
                    red_st.append(r["k_tilde"])
                if g["full"]["stable"] != g["reduced"]["stable"]:
                    disagree.append(r["k_tilde"])
        out[name] = {"gaits": n, "stable_full_k": sorted(set(full_st)),
                     "stable_reduced_k": sorted(set(red_st)),
                     "sections_disagree_k": sorted(set(disagree))}
    return out


# --- outputs -------------------------------------------------------------------------
SERIES = (  # (model key, label, colour)
    ("slip", "SLIP (m = m_f + m_b)", "k"),
    ("slip_unit_mass", "SLIP (m = 1)", "0.6"),
    ("slipper_passive", "SLIPPER passive", "tab:blue"),
    ("slipper_p", "SLIPPER P law (phi_dot_des solved)", "tab:red"),
)


def plot_study(study: dict[str, Any], path: str | Path | None = None):
    """max|lambda| (full and reduced), duty factor, frequency vs k~, and multipliers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=FIG_SIZE)
    rows = study["rows"]
    for key, label, colour in SERIES:
        ks, full, red, duty, freq = [], [], [], [], []
        for r in rows:
            for g in r[key]:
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
    ax[0, 0].axhline(1.0, color="0.3", lw=0.8, ls="--")
    ax[0, 0].set_yscale("log")
    ax[0, 0].set_ylabel("max |λ| (nontrivial)")
    ax[0, 0].set_title("stability: full section (o) vs reduced, speed held (x)")
    ax[0, 0].legend(fontsize=6)
    ax[0, 1].axhline(study["config"]["duty_min"], color="0.3", lw=0.8, ls="--")
    ax[0, 1].set_ylabel("duty factor")
    ax[0, 1].set_title("duty factor (> 0.25 reported)")
    ax[1, 0].set_ylabel("running frequency [1 / (l0/v)]")
    ax[1, 0].set_title("stride frequency")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_xlabel("k~ = k l0² / (m_b v²)")
    t = np.linspace(0, 2 * np.pi, 361)
    a = ax[1, 1]
    a.plot(np.cos(t), np.sin(t), "k-", lw=0.8)
    for key, marker in (("slipper_p", "o"), ("slipper_passive", "s")):
        for r in rows:
            for g in r[key]:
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
    a.set_xlabel("Re λ")
    a.set_ylabel("Im λ")
    a.set_title("SLIPPER multipliers, all k~")
    a.legend(fontsize=7)
    cfg = study["config"]
    fig.suptitle(f"SLIPPER vs SLIP, source units: beta = {cfg['beta_deg']:g}°, "
                 f"g~ = {cfg['g_tilde']:g}, K~ = {cfg['gain_tilde']:g}", fontsize=10)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def table(study: dict[str, Any]) -> str:
    lines = [f"{'k~':>6} {'model':<16} {'duty':>6} {'freq':>7} {'max|l| full':>12} "
             f"{'max|l| red':>11} {'stable f/r':>10} {'phi_dot_des':>11}"]
    for r in study["rows"]:
        for key, _, _ in SERIES:
            for g in r[key]:
                flags = "/".join("yes" if g[sec]["stable"] else "no"
                                 for sec in ("full", "reduced"))
                lines.append(
                    f"{r['k_tilde']:6.2f} {key:<16} {g['duty_factor']:6.3f} "
                    f"{g['frequency']:7.4f} {g['full']['max_abs']:12.5f} "
                    f"{g['reduced']['max_abs']:11.5f} {flags:>10} "
                    f"{g.get('phi_dot_des', float('nan')):11.5f}")
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    lo, hi = args.k_range
    if not (0 < lo < hi):
        args._parser.error(f"--k-range must be 0 < LO < HI, got {[lo, hi]}")
    study = run_study(np.linspace(lo, hi, args.n_k), beta_deg=args.beta,
                      g_tilde=args.g_tilde, gain_tilde=args.gain, duty_min=args.duty_min)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "slipper_study.json").write_text(json.dumps(study, indent=1, default=jsonable))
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
        description="Exact periodic gaits of SLIPPER (passive and with the P law on the "
                    "pitch rate) and SLIP over k~ at the source's configuration; "
                    "multipliers on the full touchdown section (speed free) and the "
                    "source's reduced one (speed held at 1), duty factor, running "
                    "frequency. Writes slipper_study.json and slipper_study.png.")
    p.add_argument("--out", default="runs/analysis/slipper_study", help="output directory")
    p.add_argument("--k-range", type=positive_float, nargs=2, metavar=("LO", "HI"),
                   default=K_TILDE_RANGE, help="k~ range (default 7 11)")
    p.add_argument("--n-k", type=positive_int, default=N_K, help=f"k~ grid points (default {N_K})")
    p.add_argument("--beta", type=touchdown_angle_deg, default=BETA_DEG,
                   help=f"touchdown angle from the ground [deg] (default {BETA_DEG:g})")
    p.add_argument("--g-tilde", type=positive_float, default=G_TILDE,
                   help=f"g l0 / v^2 (default {G_TILDE:g})")
    p.add_argument("--gain", type=nonnegative_float, default=GAIN_TILDE,
                   help=f"P gain K / (m_b l0 v) (default {GAIN_TILDE:g})")
    p.add_argument("--duty-min", type=_duty_min, default=DUTY_MIN,
                   help=f"report gaits with a larger duty factor (default {DUTY_MIN:g})")
    p.set_defaults(func=_cmd, _parser=p)
