"""Drawing of the runners (matplotlib; no screen needed for ``rgb_array``).

Two things are drawn:

- a :class:`Pose`: the runner at one instant (a section state), as an env describes it
  (``StrideEnv._pose``): the main mass, the leg, a pendulum bob (SLIPPER), a pitched
  body bar (the hopper) or a spinning body drawn as a wheel with its further spokes
  (the flywheel SLIP and the spoked runner), and the ground;
- a recorded stride (``Stride.trajectory``): works for every model whose ``Trajectory``
  has columns "x", "y" (the hip or point mass) and optionally "x_b", "y_b" (a second
  body mass, SLIPPER), "theta" (the hopper's pitch) or "phi" and "omega" (a spinning
  body's angle and rate: the flywheel SLIP, and with ``traj.spacing`` the spoked
  runner). It draws the ground, the path, and the leg and the body's rotation at
  touchdown and liftoff (a spinning body also where the stride starts and ends, so
  that its turn in flight shows; the spoked runner's every spoke).

:func:`render_scene` turns either into an (H, W, 3) uint8 frame (``render_mode=
"rgb_array"``); :class:`HumanWindow` shows frames in a matplotlib window
(``render_mode="human"``): non-blocking, and a silent no-op display on a
non-interactive backend such as Agg (headless machines, ``MPLBACKEND=Agg``).
Nothing here switches the user's matplotlib backend.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

FIG_SIZE_IN = (6.4, 3.2)  #: figure size [inch]
DPI = 100  #: dots per inch -> 640 x 320 pixel frames
BODY_HALF_LENGTH = 0.25  #: half length of the hopper's drawn body bar [leg lengths]
#: smallest drawn radius of a spinning body's wheel (r_g may be 0) [leg lengths]
WHEEL_MIN_RADIUS = 0.06
LEGEND_HEADROOM = 0.6  #: free space above a drawn stride, for the legend [leg lengths]
#: axes placement in figure fractions: room for the tick labels, axis labels and title
AXES_MARGINS = {"left": 0.12, "right": 0.98, "bottom": 0.15, "top": 0.9}
HUMAN_PAUSE_S = 1e-3  #: time given to an interactive GUI event loop per frame [s]
#: matplotlib backends without a window: the human mode draws but shows nothing
NON_INTERACTIVE_BACKENDS = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


@dataclass(frozen=True)
class Pose:
    """The runner at one instant, in metres, in the frame of its section state (the
    ground of that state at height ``ground``).

    Attributes:
        mass: (x, y) of the main mass: SLIP's point mass, SLIPPER's hip (frame mass),
            the hopper's centre of mass (also the centre of its body bar).
        leg_top, foot: the ends of the leg [m].
        bob: (x, y) of a second body mass hanging from ``mass`` (SLIPPER's pendulum
            body), drawn with its link; None if the model has none.
        pitch: the pitch [rad] of a rigid body centred on ``mass`` (the hopper; positive
            pitched forward, i.e. clockwise), drawn as a bar; None if the model has none.
        ground: ground height [m].
        body_angle: the rotation [rad] of a body spinning about ``mass`` (the flywheel
            SLIP, the spoked runner), measured like the leg angle θ: the drawn wheel's
            mark points from ``mass`` along (cos a, −sin a), where a leg locked to the
            body at θ = a would point; None if the model has none.
        body_radius: the radius [m] of that wheel (the radius of gyration r_g; drawn at
            least WHEEL_MIN_RADIUS l0).
        spokes: angles [rad] (measured like θ) of further spokes of rest length l0
            drawn from ``mass`` (the spoked runner's unloaded spokes); () if none.
    """

    mass: tuple[float, float]
    leg_top: tuple[float, float]
    foot: tuple[float, float]
    bob: tuple[float, float] | None = None
    pitch: float | None = None
    ground: float = 0.0
    body_angle: float | None = None
    body_radius: float = 0.0
    spokes: tuple[float, ...] = ()


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    # fixed margins (fractions of the figure) instead of tight_layout, which costs more
    # than the drawing itself
    fig.subplots_adjust(**AXES_MARGINS)
    return fig


def _pitch_bar(ax, x: float, y: float, theta: float, l0: float, **kwargs: Any) -> None:
    """A bar of half length BODY_HALF_LENGTH l0 through (x, y), pitched by ``theta``
    (positive = pitched forward, i.e. clockwise)."""
    dx = BODY_HALF_LENGTH * l0 * math.cos(theta)
    dy = -BODY_HALF_LENGTH * l0 * math.sin(theta)
    ax.plot([x - dx, x + dx], [y - dy, y + dy], color="tab:purple", lw=4,
            solid_capstyle="round", **kwargs)


def spoke_tip(x: float, y: float, angle: float, length: float) -> tuple[float, float]:
    """The tip of a spoke (or leg) of ``length`` [m] from (x, y) at the leg angle
    ``angle`` [rad] from the ground (the hub sits at (−l cos θ, l sin θ) from its foot)."""
    return x + length * math.cos(angle), y - length * math.sin(angle)


def draw_wheel(ax, x: float, y: float, angle: float, radius: float, l0: float,
               spokes: tuple[float, ...] = (), label: str | None = None,
               spoke_label: str | None = None, alpha: float = 1.0) -> None:
    """A spinning body about (x, y): a circle of ``radius`` [m] (at least
    WHEEL_MIN_RADIUS l0) with a radial mark at the body angle ``angle`` [rad] (measured
    like θ, :func:`spoke_tip`), and a spoke of length l0 at each angle of ``spokes``."""
    from matplotlib.patches import Circle

    r = max(radius, WHEEL_MIN_RADIUS * l0)
    for k, a in enumerate(spokes):
        ax.plot(*zip((x, y), spoke_tip(x, y, a, l0)), color="tab:olive", lw=1, alpha=alpha,
                label=spoke_label if k == 0 else None)
    ax.add_patch(Circle((x, y), r, fill=False, color="tab:purple", lw=1.5, alpha=alpha,
                        label=label))
    ax.plot(*zip((x, y), spoke_tip(x, y, angle, r)), color="tab:purple", lw=2.5, alpha=alpha)


def draw_pose(ax, pose: Pose, l0: float = 1.0, label: str | None = None) -> None:
    """Draw a :class:`Pose` on a matplotlib Axes (metres, equal aspect)."""
    mx, my = pose.mass
    xs = [mx, pose.leg_top[0], pose.foot[0]] + ([pose.bob[0]] if pose.bob else [])
    ys = [my, pose.leg_top[1], pose.foot[1], pose.ground] + ([pose.bob[1]] if pose.bob else [])
    for a in pose.spokes:
        tx, ty = spoke_tip(mx, my, a, l0)
        xs.append(tx)
        ys.append(ty)
    ax.plot([min(xs) - l0, max(xs) + l0], [pose.ground, pose.ground], color="0.3", lw=2)
    ax.plot([pose.leg_top[0], pose.foot[0]], [pose.leg_top[1], pose.foot[1]],
            color="tab:green", lw=2, label="leg")
    ax.plot(*pose.foot, "^", color="k", ms=8)
    if pose.leg_top != pose.mass:  # a leg offset from the mass (the hopper's dx)
        ax.plot([mx, pose.leg_top[0]], [my, pose.leg_top[1]], color="0.5", lw=1)
    if pose.bob is not None:
        ax.plot([mx, pose.bob[0]], [my, pose.bob[1]], color="0.5", lw=1)
        ax.plot(*pose.bob, "o", color="tab:purple", ms=9, label="body")
    if pose.pitch is not None:
        _pitch_bar(ax, mx, my, pose.pitch, l0, label=f"body (θ = {pose.pitch:+.3f} rad)")
    if pose.body_angle is not None:
        draw_wheel(ax, mx, my, pose.body_angle, pose.body_radius, l0, pose.spokes,
                   label=f"body (φ = {pose.body_angle:+.3f} rad)",
                   spoke_label="spokes" if pose.spokes else None)
    ax.plot(mx, my, "o", color="k", ms=6)
    # room around the runner (data limits, so that the equal aspect can still adjust them)
    ax.update_datalim([(min(xs) - l0, min(ys) - 0.2 * l0), (max(xs) + l0, max(ys) + 0.5 * l0)])
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if label:
        ax.set_title(label, fontsize=9)


def _has_samples(stride) -> bool:
    traj = None if stride is None else stride.trajectory
    return (traj is not None and len(traj.t) > 0
            and bool((np.isfinite(traj["x"]) & np.isfinite(traj["y"])).any()))


def _draw_spinning_body(ax, traj, model, finite: np.ndarray, l0: float) -> float:
    """The wheel of a body spinning about the hub (``traj`` columns "phi", "omega") where
    the stride starts, at touchdown, at liftoff and where it ends (start and end drawn
    fainter); with ``traj.spacing`` (the spoked runner) every spoke at touchdown and at
    liftoff, the spoke k at the angle phi − k·spacing (the stance spoke meets its foot
    there). Returns the highest point drawn [m]."""
    radius = float(getattr(model.params, "r_g", 0.0))
    spacing = getattr(traj, "spacing", None)
    d = 0 if spacing is None else int(round(2.0 * math.pi / spacing))
    t = traj.t
    idx = np.flatnonzero(finite)
    marks = [(int(idx[0]), False)]  # (sample, at an event)
    for name in ("touchdown", "liftoff"):
        t_ev = traj.events.get(name)
        if t_ev is not None and math.isfinite(t_ev):
            marks.append((int(idx[np.argmin(np.abs(t[idx] - t_ev))]), True))
    if int(idx[-1]) not in [j for j, _ in marks]:
        marks.append((int(idx[-1]), False))
    tips = []
    top = -math.inf
    first_spokes = True
    for n, (j, event) in enumerate(marks):
        x, y, phi = float(traj["x"][j]), float(traj["y"][j]), float(traj["phi"][j])
        spokes = tuple(phi - k * spacing for k in range(d)) if d and event else ()
        draw_wheel(ax, x, y, phi, radius, l0, spokes, alpha=1.0 if event else 0.5,
                   label="body (wheel, mark at φ)" if n == 0 else None,
                   spoke_label="spokes" if spokes and first_spokes else None)
        first_spokes = first_spokes and not spokes
        tips += [spoke_tip(x, y, a, l0) for a in spokes]
        top = max(top, y + max(radius, WHEEL_MIN_RADIUS * l0))
    if tips:
        ax.update_datalim(tips)
        top = max(top, max(ty for _, ty in tips))
    return top


def draw_stride(ax, stride, model, ground: float = 0.0) -> None:
    """Draw a recorded stride on a matplotlib Axes (the trajectory's frame, metres).

    ``stride`` must carry a trajectory with at least one finite sample (see
    :func:`draw_scene` for strides without one). A failed stride draws the samples up to
    the failure and names it in the title. ``ground`` is unused (kept for callers): the
    ground line is the stance ground of the trajectory's own frame.
    """
    traj = stride.trajectory
    l0 = getattr(model.params, "l0", 1.0)
    finite = np.isfinite(traj["x"]) & np.isfinite(traj["y"])
    x, y = traj["x"][finite], traj["y"][finite]
    t = traj.t[finite]
    fx, fy = traj.foot
    foot_known = math.isfinite(fx) and math.isfinite(fy)
    # the stance ground in the trajectory's frame (the foot stands on it); the env's
    # absolute height is in another frame on uneven terrain
    gy = getattr(traj, "ground", fy)
    if not math.isfinite(gy):
        gy = 0.0
    ax.plot([x.min() - 0.5 * l0, x.max() + 0.5 * l0], [gy, gy], color="0.3", lw=2)
    ax.plot(x, y, color="tab:blue", lw=1.5, label="hip / COM path")
    # the hopper's "theta" is its body pitch; SLIPPER's "theta" (beside "l") is the leg angle
    pitched_body = "theta" in traj.names and "l" not in traj.names
    # a body spinning about the hub (flywheel SLIP, spoked runner): angle "phi", rate "omega"
    spinning_body = "phi" in traj.names and "omega" in traj.names
    top = y.max()  # the highest point drawn [m]
    if spinning_body:
        top = max(top, _draw_spinning_body(ax, traj, model, finite, l0))
    for name, colour in (("touchdown", "tab:green"), ("liftoff", "tab:red")):
        t_ev = traj.events.get(name)
        if t_ev is None or not math.isfinite(t_ev):
            continue
        i = int(np.argmin(np.abs(t - t_ev)))
        j = int(np.flatnonzero(finite)[i])  # the same sample among all columns
        if foot_known and pitched_body:
            # the hopper's leg is vertical, a distance dx ahead of the COM
            ax.plot([fx, fx], [fy, y[i]], color=colour, lw=2, label=f"leg at {name}")
            ax.plot([x[i], fx], [y[i], y[i]], color="0.5", lw=1)
        elif foot_known:
            ax.plot([fx, x[i]], [fy, y[i]], color=colour, lw=2, label=f"leg at {name}")
        ax.plot(x[i], y[i], "o", color="k", ms=6)
        if "x_b" in traj.names:
            ax.plot([x[i], traj["x_b"][j]], [y[i], traj["y_b"][j]], color="0.5", lw=1)
            ax.plot(traj["x_b"][j], traj["y_b"][j], "o", color="tab:purple", ms=9)
        elif pitched_body:
            th = float(traj["theta"][j])
            _pitch_bar(ax, x[i], y[i], th, l0, label=f"body at {name} (θ = {th:+.3f} rad)")
    if "x_b" in traj.names:
        ok = finite & np.isfinite(traj["x_b"]) & np.isfinite(traj["y_b"])
        ax.plot(traj["x_b"][ok], traj["y_b"][ok], color="tab:purple", lw=1, ls="--",
                label="body path")
    if foot_known:
        ax.plot(fx, fy, "^", color="k", ms=8)
    if stride.failure is not None:
        title = f"failure: {stride.failure}"
        if math.isfinite(stride.t_stance):
            title += f" after {stride.t_stance:.3f} s of stance"
    else:
        title = f"stance {stride.t_stance:.3f} s, flight {stride.t_flight:.3f} s"
        if not math.isnan(stride.duty_factor):
            title += f", duty factor {stride.duty_factor:.2f}"
    ax.set_title(title, fontsize=9)
    # headroom above the path for the legend, so that it covers no data
    ax.update_datalim([(x.min() - 0.5 * l0, min(gy, y.min()) - 0.2 * l0),
                       (x.max() + 0.5 * l0, top + LEGEND_HEADROOM * l0)])
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper right", ncols=2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_scene(ax, pose: Pose, stride, model) -> None:
    """The env's picture: the recorded stride if it has samples, else ``pose`` (the
    section state before the stride, or the reset state when ``stride`` is None) with
    the failure named if the stride failed before any sample was recorded."""
    if _has_samples(stride):
        draw_stride(ax, stride, model)
        return
    l0 = getattr(model.params, "l0", 1.0)
    if stride is None:
        label = "section state (no stride yet)"
    else:
        label = f"failure: {stride.failure} (from this section state)"
    draw_pose(ax, pose, l0, label)


def _annotate_action(ax, action, names) -> None:
    if action is not None:
        label = ", ".join(f"{n}={v:.3f}" for n, v in zip(names, np.atleast_1d(action)))
        ax.text(0.01, 0.97, label, transform=ax.transAxes, va="top", fontsize=8)


def _frame(fig) -> np.ndarray:
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(buf[..., :3])


def render_scene(pose: Pose, stride, action, model) -> np.ndarray:
    """The env's picture (:func:`draw_scene`) as an (H, W, 3) uint8 array."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    draw_scene(ax, pose, stride, model)
    _annotate_action(ax, action, getattr(model, "action_names", ()))
    return _frame(fig)


def render_stride(stride, action, model, ground: float = 0.0) -> np.ndarray:
    """A recorded stride with samples as an (H, W, 3) uint8 array."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    draw_stride(ax, stride, model, ground)
    _annotate_action(ax, action, getattr(model, "action_names", ()))
    return _frame(fig)


def interactive_backend() -> bool:
    """True if matplotlib's backend opens windows (not Agg, pdf, svg, inline, ...)."""
    import matplotlib

    name = matplotlib.get_backend().lower()
    return name not in NON_INTERACTIVE_BACKENDS and "inline" not in name


class HumanWindow:
    """A matplotlib window that shows rgb frames without blocking (``render_mode=
    "human"``). On a non-interactive backend (Agg) the frame is drawn into the figure but
    nothing is shown and no warning is raised. ``close()`` closes the window."""

    def __init__(self, title: str = "slip_envs") -> None:
        self.title = title
        self._fig = None
        self._image = None

    def show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._fig is None or not plt.fignum_exists(self._fig.number):
            # a figure of its own (numbered, not named: two envs never share a window)
            self._fig = plt.figure(figsize=FIG_SIZE_IN, dpi=DPI)
            manager = self._fig.canvas.manager
            if manager is not None:
                manager.set_window_title(self.title)
            ax = self._fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        if interactive_backend():
            plt.show(block=False)
            self._fig.canvas.draw_idle()
            plt.pause(HUMAN_PAUSE_S)
        # a non-interactive backend (Agg) has no window: the frame is kept, not drawn

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = None
        self._image = None

    def __getstate__(self) -> dict[str, Any]:
        return {"title": self.title}  # a window is not copied with the env

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["title"])
