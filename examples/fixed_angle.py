"""Fixed-angle SLIP strides: print the apex heights and plot them to a PNG.

    python examples/fixed_angle.py [--beta-deg 68] [--strides 20] [--out runs/fixed_angle.png]

At β = 68° the human SLIP (m = 80 kg, k = 20 kN/m, l0 = 1 m) is self-stable
(Seyfarth et al. 2002): a perturbed apex height converges back to the periodic gait.
"""
from __future__ import annotations

import argparse
import math
import os

import numpy as np

from slip_envs.models import SLIP, SLIPParams


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--beta-deg", type=float, default=68.0, help="touchdown angle from the ground [deg]")
    ap.add_argument("--strides", type=int, default=20, help="number of strides")
    ap.add_argument("--y0", type=float, default=1.0, help="initial apex height [m]")
    ap.add_argument("--vx0", type=float, default=5.0, help="initial apex speed [m/s]")
    ap.add_argument("--out", default="runs/fixed_angle.png", help="PNG path")
    args = ap.parse_args(argv)
    if not 0.0 < args.beta_deg < 180.0:
        ap.error(f"--beta-deg must be in (0, 180), got {args.beta_deg}")
    if args.strides < 1:
        ap.error(f"--strides must be >= 1, got {args.strides}")

    model = SLIP(SLIPParams())
    beta = np.array([math.radians(args.beta_deg)])
    state = np.array([args.y0, args.vx0])
    heights = [state[0]]
    print(f"SLIP, beta = {args.beta_deg:.1f} deg from the ground")
    print(f"{'stride':>6} {'apex y [m]':>11} {'vx [m/s]':>9} {'duty':>6}")
    print(f"{0:>6} {state[0]:>11.5f} {state[1]:>9.4f} {'':>6}")
    for n in range(1, args.strides + 1):
        s = model.stride(state, beta)
        if s.failure is not None:
            print(f"{n:>6} failed: {s.failure}")
            break
        state = s.state
        heights.append(state[0])
        print(f"{n:>6} {state[0]:>11.5f} {state[1]:>9.4f} {s.duty_factor:>6.3f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(range(len(heights)), heights, "o-")
    ax.set_xlabel("stride")
    ax.set_ylabel("apex height y [m]")
    ax.set_title(f"SLIP at a fixed touchdown angle of {args.beta_deg:.1f} deg")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
