"""Rendering geometry: the legs drawn at touchdown and liftoff join the foot to the hip
of the recorded stride (SLIP, SLIPPER) or stand vertical at the foot (the hopper), and
the legend leaves the drawn path uncovered."""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from slip_envs.models import SLIP, SLIPPER, Hopper, SLIPPERParams
from slip_envs.render import draw_stride


def _axes():
    fig = Figure()
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _lines(ax) -> dict[str, np.ndarray]:
    return {ln.get_label(): np.column_stack(ln.get_data()) for ln in ax.get_lines()}


@pytest.mark.parametrize("model, state, action", [
    (SLIP(), [1.0, 5.0], [np.deg2rad(68)]),
    (SLIPPER(SLIPPERParams(hip_mode="p", hip_gain=60.0, pitch_rate_action=True)),
     [0.97, 7.0, 0.0, 0.0], [1.152, -0.178]),
], ids=["SLIP", "SLIPPER"])
def test_legs_join_the_foot_to_the_hip_at_the_events(model, state, action):
    s = model.stride(np.array(state), np.array(action), record=True)
    assert s.ok
    tr = s.trajectory
    fig, ax = _axes()
    draw_stride(ax, s, model)
    lines = _lines(ax)
    for event in ("touchdown", "liftoff"):
        leg = lines[f"leg at {event}"]
        i = int(np.argmin(np.abs(tr.t - tr.events[event])))
        np.testing.assert_allclose(leg[0], tr.foot, atol=1e-12)
        np.testing.assert_allclose(leg[1], [tr["x"][i], tr["y"][i]], atol=1e-12)
        # a leg of (about) rest length, not a vertical stub
        assert abs(np.linalg.norm(leg[1] - leg[0]) - model.params.l0) < 0.02 * model.params.l0


def test_hopper_leg_is_vertical_at_the_foot():
    model = Hopper()
    s = model.stride(np.array([0.02, 0.1]), np.array([0.01]), record=True)
    fig, ax = _axes()
    draw_stride(ax, s, model)
    leg = _lines(ax)["leg at touchdown"]
    assert leg[0, 0] == leg[1, 0] == s.trajectory.foot[0]


def test_legend_leaves_the_path_uncovered():
    model = SLIP()
    s = model.stride(np.array([1.0, 5.0]), np.array([np.deg2rad(68)]), record=True)
    fig, ax = _axes()
    draw_stride(ax, s, model)
    fig.canvas.draw()
    box = ax.get_legend().get_window_extent()
    path = ax.transData.transform(np.column_stack([s.trajectory["x"], s.trajectory["y"]]))
    inside = ((path[:, 0] >= box.x0) & (path[:, 0] <= box.x1)
              & (path[:, 1] >= box.y0) & (path[:, 1] <= box.y1))
    assert not inside.any()
