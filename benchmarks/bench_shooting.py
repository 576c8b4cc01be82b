"""Single shooting, multiple shooting and collocation side by side, in one run.

    .venv/bin/python benchmarks/bench_shooting.py [--repeat 3] [--starts 41]

For a set of periodic gaits (SLIP on the apex and touchdown sections, stable and
unstable; the spring hopper under discrete PD and P foot placement), each solver of
``find_fixed_point`` is timed from the same start (best of --repeat, after a warm-up
that compiles the kernels and loads IPOPT): milliseconds per solve, the ratio to single
shooting, Newton (or IPOPT) iterations, the scaled distance of the gait from single
shooting's, and the nontrivial multipliers. Collocation runs only with the ``[opt]``
extra (casadi).

Then the reach of each solver: from --starts touchdown angles δ0 evenly spread over
[0, 0.35] rad on SLIP's touchdown section at β = 70.5° (1 m / 5 m/s energy; the gait
δ* = 0.0078 rad has the multiplier −13.4), how many starts reach δ*.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slip_envs._extras import has
from slip_envs.agents.policy import LinearPolicy
from slip_envs.analysis.fixed_points import find_fixed_point
from slip_envs.models import SLIP, Hopper, HopperParams, SLIPParams, SLIPTouchdown

SOLVERS = ("single_shooting", "multiple_shooting", "collocation")
P_SLIP = SLIPParams()
APEX = SLIP(P_SLIP)
ENERGY = APEX.energy([1.0, 5.0])  #: the 1 m / 5 m/s energy shell [J]
SAME_GAIT = 1e-8  #: a start reached the gait if within this (scaled) [-]


def touchdown_model(beta_deg: float) -> SLIPTouchdown:
    beta = math.radians(beta_deg)
    v = math.sqrt(2.0 * (ENERGY / P_SLIP.m - P_SLIP.g * P_SLIP.l0 * math.sin(beta)))
    return SLIPTouchdown(P_SLIP, speed=v)


def cases() -> list[tuple[str, object, dict]]:
    hopper = Hopper(HopperParams(vertical="spring"))
    x0, u0 = hopper.nominal_state()
    _, A, B = hopper.linearize(x0, u0)
    b1, b2, T = -B[0, 0], -B[1, 0], A[0, 1]
    kp = 1.0 / (b2 * T)
    kd = (2.0 - b1 * kp) / b2
    out = []
    for beta_deg, y0 in ((68.0, 0.95), (67.0, 1.2), (70.0, 0.95), (70.5, 0.95)):
        out.append((f"SLIP apex {beta_deg}° from y={y0}", APEX,
                    dict(state_guess=APEX.state_from_energy(y0, ENERGY),
                         action=[math.radians(beta_deg)], energy=ENERGY)))
    for beta_deg, d0 in ((68.0, 0.1), (70.5, 0.0)):
        out.append((f"SLIP touchdown {beta_deg}° from δ={d0}", touchdown_model(beta_deg),
                    dict(state_guess=[d0], action=[math.radians(beta_deg)])))
    for name, K in (("PD", [[kp, kd, 0.0]]), ("P", [[kp, 0.0, 0.0]])):
        out.append((f"spring hopper, {name} policy", hopper,
                    dict(state_guess=[0.0, 0.3, 1.0],
                         policy=LinearPolicy([0.1, 0.0, 1.2], [0.0], K))))
    return out


def timed(model, kw: dict, solver: str, repeat: int):
    best, fp = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        fp = find_fixed_point(model, method=solver, **kw)
        best = min(best, time.perf_counter() - t)
    return best, fp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timings per solve (best kept)")
    ap.add_argument("--starts", type=int, default=41, help="starts of the reach test")
    args = ap.parse_args()
    solvers = [s for s in SOLVERS if s != "collocation" or has("casadi")]
    if "collocation" not in solvers:
        print("casadi is not installed: collocation skipped (pip install 'slip-envs[opt]')")
    all_cases = cases()
    for _, model, kw in all_cases[:1] + all_cases[-1:]:  # warm-up: kernels, IPOPT
        for s in solvers:
            find_fixed_point(model, method=s, **kw)
    print(f"{'case':38s} {'solver':18s} {'ms':>8s} {'x SS':>6s} {'iter':>5s} "
          f"{'|x - x_SS|':>10s}  multipliers")
    for name, model, kw in all_cases:
        t_ss, ss = timed(model, kw, "single_shooting", args.repeat)
        for s in solvers:
            t, fp = (t_ss, ss) if s == "single_shooting" else timed(model, kw, s, args.repeat)
            d = (np.max(np.abs(fp.state - ss.state)) / max(1.0, np.max(np.abs(ss.state)))
                 if fp.converged and ss.converged else math.nan)
            lam = ", ".join(f"{z.real:+.4f}" + (f"{z.imag:+.4f}j" if abs(z.imag) > 1e-12 else "")
                            for z in fp.nontrivial) if fp.converged else fp.failure
            print(f"{name:38s} {s:18s} {1e3 * t:8.2f} {t / t_ss:6.1f} {fp.iterations:5d} "
                  f"{d:10.1e}  {lam}")
    # reach: which starts lead to the strongly unstable gait
    model = touchdown_model(70.5)
    beta = [math.radians(70.5)]
    star = find_fixed_point(model, [0.0], beta).state
    starts = np.linspace(0.0, 0.35, args.starts)
    print(f"\nreach on SLIP's touchdown section at 70.5° (gait δ* = {star[0]:.6f} rad, "
          f"{args.starts} starts δ0 in [0, 0.35] rad):")
    for s in solvers:
        hits, t0 = 0, time.perf_counter()
        for d0 in starts:
            fp = find_fixed_point(model, [d0], beta, method=s)
            hits += bool(fp.converged and abs(fp.state[0] - star[0]) <= SAME_GAIT)
        print(f"  {s:18s} reaches δ* from {hits:3d} of {starts.size} starts "
              f"({time.perf_counter() - t0:.2f} s)")


if __name__ == "__main__":
    main()
