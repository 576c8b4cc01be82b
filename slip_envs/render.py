"""rgb_array drawing of one stride (matplotlib, Agg backend, no screen needed).

Works for every model whose ``Trajectory`` has columns "x", "y" (the hip or point
mass) and optionally "x_b", "y_b" (a second body mass, SLIPPER) or "theta" (the
hopper's pitch). Draws the ground, the path, the leg at touchdown and liftoff.
"""
from __future__ import annotations

import math

import numpy as np

FIG_SIZE_IN = (6.4, 3.2)  #: figure size [inch]
DPI = 100  #: dots per inch -> 640 x 320 pixel frames
BODY_HALF_LENGTH = 0.25  #: half length of the hopper's drawn body bar [leg lengths]


def _figure():
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def draw_stride(ax, stride, model, ground: float = 0.0) -> None:
    """Draw a recorded stride on a matplotlib Axes (world frame, metres)."""
    traj = None if stride is None else stride.trajectory
    l0 = getattr(model.params, "l0", 1.0)
    if traj is None:
        ax.text(0.5, 0.5, "no stride yet" if stride is None else f"failure: {stride.failure}",
                transform=ax.transAxes, ha="center", va="center")
        ax.axhline(ground, color="0.3", lw=2)
        ax.set_xlim(-l0, 2 * l0)
        ax.set_ylim(min(ground, 0) - 0.1 * l0, 2 * l0)
        return
    x, y = traj["x"], traj["y"]
    fx, fy = traj.foot
    # the stance ground in the trajectory's frame (the foot stands on it); ``ground``
    # (the env's absolute height) is in another frame on uneven terrain
    gy = getattr(traj, "ground", fy)
    ax.plot([x.min() - 0.5 * l0, x.max() + 0.5 * l0], [gy, gy], color="0.3", lw=2)
    ax.plot(x, y, color="tab:blue", lw=1.5, label="hip / COM path")
    for name, colour in (("touchdown", "tab:green"), ("liftoff", "tab:red")):
        t_ev = traj.events.get(name)
        if t_ev is None:
            continue
        i = int(np.argmin(np.abs(traj.t - t_ev)))
        ax.plot([fx, x[i]], [fy, y[i]], color=colour, lw=2, label=f"leg at {name}")
        ax.plot(x[i], y[i], "o", color="k", ms=6)
        if "x_b" in traj.names:
            ax.plot([x[i], traj["x_b"][i]], [y[i], traj["y_b"][i]], color="0.5", lw=1)
            ax.plot(traj["x_b"][i], traj["y_b"][i], "o", color="tab:purple", ms=9)
        elif "theta" in traj.names:
            # the hopper's body: a bar through the COM, pitched by theta (positive =
            # pitched forward, i.e. clockwise)
            th = traj["theta"][i]
            dx, dy = BODY_HALF_LENGTH * l0 * math.cos(th), -BODY_HALF_LENGTH * l0 * math.sin(th)
            ax.plot([x[i] - dx, x[i] + dx], [y[i] - dy, y[i] + dy], color="tab:purple", lw=4,
                    solid_capstyle="round", label=f"body at {name} (θ = {th:+.3f} rad)")
    if "x_b" in traj.names:
        ax.plot(traj["x_b"], traj["y_b"], color="tab:purple", lw=1, ls="--", label="body path")
    ax.plot(fx, fy, "^", color="k", ms=8)
    title = f"stance {stride.t_stance:.3f} s, flight {stride.t_flight:.3f} s"
    if not math.isnan(stride.duty_factor):
        title += f", duty factor {stride.duty_factor:.2f}"
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def render_stride(stride, action, model, ground: float = 0.0) -> np.ndarray:
    """The last stride as an (H, W, 3) uint8 array."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    draw_stride(ax, stride, model, ground)
    if action is not None:
        names = getattr(model, "action_names", ())
        label = ", ".join(f"{n}={v:.3f}" for n, v in zip(names, np.atleast_1d(action)))
        ax.text(0.01, 0.97, label, transform=ax.transAxes, va="top", fontsize=8)
    fig.tight_layout()
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(buf[..., :3])
