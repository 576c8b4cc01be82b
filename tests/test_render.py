"""Rendering geometry: the legs drawn at touchdown and liftoff join the foot to the hip
of the recorded stride (SLIP, SLIPPER, flywheel SLIP, spoked runner) or stand vertical
at the foot (the hopper), a spinning body's wheel marks its recorded angle and the
spoked runner's spokes are all drawn, and the legend leaves the drawn path (and the
spokes) uncovered."""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from slip_envs.models import SLIP, SLIPPER, FlywheelSLIP, Hopper, SLIPPERParams, SpokedRunner
from slip_envs.render import WHEEL_MIN_RADIUS, draw_pose, draw_stride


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
    (FlywheelSLIP(), [1.0, 5.0, 4.076], [np.deg2rad(66.49)]),
    (SpokedRunner(), [1.8752, 1.6830, 2.6728], [1.0]),
], ids=["SLIP", "SLIPPER", "FlywheelSLIP", "SpokedRunner"])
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


def _olive_lines(ax):
    return [np.column_stack(ln.get_data()) for ln in ax.get_lines()
            if ln.get_color() == "tab:olive"]


@pytest.mark.parametrize("model, state, action, d", [
    (FlywheelSLIP(), [1.0, 5.0, 4.076], [np.deg2rad(66.49)], 0),
    (SpokedRunner(), [1.8752, 1.6830, 2.6728], [1.0], 6),
], ids=["FlywheelSLIP", "SpokedRunner"])
def test_spinning_body_wheels_and_every_spoke(model, state, action, d):
    s = model.stride(np.array(state), np.array(action), record=True)
    assert s.ok
    tr = s.trajectory
    fig, ax = _axes()
    draw_stride(ax, s, model)
    l0, r = model.params.l0, max(model.params.r_g, WHEEL_MIN_RADIUS * model.params.l0)
    wheels = [p for p in ax.patches if hasattr(p, "get_radius")]
    # where the stride starts, at touchdown and liftoff, and where it ends (the spoked
    # runner's section is the liftoff, so its end is the liftoff)
    assert len(wheels) == (4 if d == 0 else 3)
    assert all(w.get_radius() == pytest.approx(r) for w in wheels)
    marks = [np.column_stack(ln.get_data()) for ln in ax.get_lines()
             if ln.get_color() == "tab:purple"]
    for event in ("touchdown", "liftoff"):
        i = int(np.argmin(np.abs(tr.t - tr.events[event])))
        hub = np.array([tr["x"][i], tr["y"][i]])
        phi = tr["phi"][i]
        tip = hub + r * np.array([np.cos(phi), -np.sin(phi)])
        assert any(np.allclose(m, [hub, tip], atol=1e-12) for m in marks), event
        # at the events the body is locked to the stance leg: the mark points at the foot
        # (the spoked runner's mark is its spoke 0, traj.spoke spacings ahead of the leg)
        a = phi - (tr.spoke * tr.spacing if d else 0.0)
        to_foot = np.asarray(tr.foot) - hub
        assert np.allclose([np.cos(a), -np.sin(a)], to_foot / np.linalg.norm(to_foot),
                           atol=1e-6)
    spokes = _olive_lines(ax)
    assert len(spokes) == 2 * d  # every spoke, at touchdown and at liftoff
    for sp in spokes:
        assert np.linalg.norm(sp[1] - sp[0]) == pytest.approx(l0)
    if d:
        # at each event one spoke ends at the foot, and they sit 2 pi / d apart
        assert sum(np.allclose(sp[1], tr.foot, atol=1e-6) for sp in spokes) == 2
        first = np.array([np.arctan2(-(sp[1] - sp[0])[1], (sp[1] - sp[0])[0]) for sp in spokes[:d]])
        gaps = np.sort(np.mod(np.diff(first), 2 * np.pi))
        np.testing.assert_allclose(gaps, 2 * np.pi - 2 * np.pi / d, atol=1e-9)
        # the legend sits above the spokes as well
        fig.canvas.draw()
        box = ax.get_legend().get_window_extent()
        tips = ax.transData.transform(np.array([sp[1] for sp in spokes]))
        assert not ((tips[:, 0] >= box.x0) & (tips[:, 0] <= box.x1)
                    & (tips[:, 1] >= box.y0) & (tips[:, 1] <= box.y1)).any()


def test_pose_without_a_spinning_body_draws_no_wheel():
    """Other models' poses are drawn as before: no wheel, no spokes."""
    from slip_envs.render import Pose

    fig, ax = _axes()
    draw_pose(ax, Pose(mass=(0.0, 1.0), leg_top=(0.0, 1.0), foot=(0.4, 0.1)))
    assert not ax.patches and not _olive_lines(ax)
    fig, ax = _axes()
    draw_pose(ax, Pose(mass=(0.0, 1.0), leg_top=(0.0, 1.0), foot=(0.4, 0.1),
                       body_angle=0.3, body_radius=0.2, spokes=(0.3 - 2.0, 0.3 - 4.0)))
    assert len(ax.patches) == 1 and len(_olive_lines(ax)) == 2
