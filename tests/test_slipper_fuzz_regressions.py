"""SLIPPER reproducers from a 48,000-stride fuzz run (tools/fuzz) and their independent checks.

Three groups, each against something the model does not compute:

* strides that ground through a large step budget (up to 0.3 s each): bounded work, the
  issue-10 limit of 50 ms per stride, a named failure;
* events a tiny time after touchdown (a hip torque of 1e115 N m; a COM nearly at rest while
  hip and body move; a leg 1e-300 rad from the ground) that came out at t_stance = 0.0
  (the runner "reversed at the touchdown instant" although its COM moved forward there, or a
  liftoff at touchdown): the time from the closed-form touchdown state and the sympy
  equations of motion (tests/reference_slipper.py);
* flights the kernel gave up on (integration_failed) although they are closed-form: a body
  below the ground at the apex, an apex pendulum angle of thousands of radians.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.optimize import brentq

import reference_slipper as R
from slip_envs.models import FAILURES
from slip_envs.models import _slipper_kernel as K
from slip_envs.models.slipper import SLIPPER, SLIPPERParams, SLIPPERTouchdown

SLOW_LIMIT = 0.050  #: issue 10: no stride over 50 ms [s]


def _best_of(fn, n: int = 3) -> tuple[float, object]:
    fn()  # compiled and warm
    best, out = math.inf, None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# --- bounded work ------------------------------------------------------------------------
SLOW = [
    # phi_dot = -6.2e10 rad/s, m_f / m_b = 1e-3: the rotation limit alone needs ~1e5 steps
    (lambda: SLIPPER(SLIPPERParams(
        m_f=4.511179972513047e-05, m_b=0.04205423521443526, r_c=0.0, I=0.004066707949847495,
        k=21.936005998769748, l0=2.093890824893548, g=1.9203527406937175)),
     [3.9886333660810727, 18.273443532192054, -1.2063757291386383, -62232870890.12949],
     [0.43417345911163124], -0.004373107063329305, "explicit"),
    # a stiff P law (the linearly implicit step) that needs more than its budget
    (lambda: SLIPPER(SLIPPERParams(
        m_f=0.13592138647895818, m_b=80.38358726196505, r_c=0.00015531060409462968, I=0.0,
        k=543777.4640111318, l0=0.14213022115260004, g=4.684473051199152, hip_mode="p",
        hip_gain=0.5818421780892818)),
     [0.16638898845386013, 0.897564058245833, -215.09518736785748, -1147.9491717422497],
     [1.3456192422059412], -7.663877950065361e-05, "stiff"),
    # free touchdown section, passive: 57,000 steps to a reversed at 0.216 s (95 ms)
    (lambda: SLIPPERTouchdown(SLIPPERParams(
        m_f=8959.626454850051, m_b=37.48253205733307, r_c=0.009400824233890551,
        I=7.8735905962737425, k=320233.4881041875, l0=1.2841313262181488,
        g=13.857787719478253), speed=None, velocity="com"),
     [0.24472036964864202, 0.2937620334950189, 12452.020567585107, 1215.4890189104085],
     [1.299073197017356], 0.0, "explicit"),
    # constant torque: 242,000 steps over its passes and refinements (0.3 s)
    (lambda: SLIPPERTouchdown(SLIPPERParams(
        m_f=0.10575019684617498, m_b=3.503358138828618, r_c=0.0014147216994368922, I=0.0,
        k=2244.9461525070346, l0=0.46067997367122027, g=8.182116197171451,
        hip_mode="constant", hip_torque=0.26230043411182546), speed=None, velocity="hip"),
     [9.010513911953955, 0.5322371841796262, 0.24683377127444128, 2.5024164770505752],
     [0.7894173874949253], 0.0, "explicit"),
]


@pytest.mark.parametrize("make, state, action, ground, step", SLOW)
def test_a_stance_that_needs_too_much_work_fails_fast(make, state, action, ground, step):
    """The passes and refinements of one stance share one step budget
    (MAX_STANCE_STEPS explicit, MAX_STIFF_STEPS stiff): such strides end as a named
    failure well within the 50 ms limit (on main: 0.1-0.3 s, up to 242,000 steps)."""
    model = make()
    seconds, s = _best_of(lambda: model.stride(state, action, ground=ground))
    assert s.failure in FAILURES
    budget = K.MAX_STIFF_STEPS if step == "stiff" else K.MAX_STANCE_STEPS
    assert s.info["steps"] <= budget + K.MAX_HALVINGS + K.EVENT_MAX_ITER
    assert seconds < SLOW_LIMIT, f"{seconds * 1e3:.1f} ms"


# --- events a tiny time after touchdown -----------------------------------------------------
def _com_ax(p: SLIPPERParams, y, tau: float) -> float:
    """The COM's horizontal acceleration at the stance state y = (l, theta, phi, l_dot,
    theta_dot, phi_dot), from the sympy equations (A q_ddot = b)."""
    Mf, ff, _ = R.lambdified()
    args = (*y, tau, *R.pvec(p))
    ldd, thdd, phdd = np.linalg.solve(np.array(Mf(*args), float),
                                      np.array(ff(*args), float).ravel())
    l, th, ph, ld, thd, phd = y
    rho_f = p.m_b * p.r_c / (p.m_f + p.m_b)
    return (-ldd * math.cos(th) + 2 * ld * thd * math.sin(th) + l * thdd * math.sin(th)
            + l * thd * thd * math.cos(th) - rho_f * phdd * math.cos(ph)
            + rho_f * phd * phd * math.sin(ph))


TINY_REVERSAL = [
    # P law on a pitch-rate action of 2.3e112 rad/s: tau ~ 4.6e115 N m (hip section)
    (SLIPPERParams(m_f=1.578634925302161, m_b=3.3923858458796885, r_c=0.5173136128870134,
                   I=0.020821207391665375, k=1484.9890499528722, l0=5.655352667125274,
                   g=7.7752282233650885, hip_mode="p", hip_gain=2016.8108996470298,
                   pitch_rate_action=True),
     dict(speed=2.2377396285114415, velocity="hip"),
     [1.1784115842070928, -1.059457315735414e-202, 2.1935890996464424e-146],
     [1.4071661659111425, 2.2912122226559164e+112], 0.0),
    # COM speed 6.8e-273 m/s while the hip and the body move at ~3 mm/s (COM section)
    (SLIPPERParams(m_f=0.08719925781652228, m_b=0.01320068202967378, r_c=0.646712131331548,
                   I=0.026814523851680178, k=172.00892765237853, l0=7.110963830959746,
                   g=26.163652823735042, hip_mode="constant",
                   hip_torque=0.006103853843950098),
     dict(speed=None, velocity="com"),
     [6.776253759252643e-273, 0.7732365553093373, -1.6509618635867607,
      -0.03385734939605077],
     [0.02885738115246504], 0.8754890272295389),
]


@pytest.mark.parametrize("p, kw, state, action, ground", TINY_REVERSAL)
def test_a_reversal_just_after_touchdown_has_its_time(p, kw, state, action, ground):
    """COM vx > 0 at touchdown and a strongly backward COM acceleration: reversed at
    t* = vx_c / |a_x| > 0 (first order, exact to far below 1e-6 at these t*), not at the
    touchdown instant (on main: t_stance = 0.0, 'reversed at once', which the decision
    rules reserve for vx_c <= 0 at touchdown)."""
    model = SLIPPERTouchdown(p, **kw)
    s = model.stride(state, action, ground=ground)
    full = [kw["speed"], *state] if kw["speed"] is not None else list(state)
    v, delta, ph, phd = full
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    beta = action[0]
    if kw["velocity"] == "hip":  # the COM's velocity from the hip's
        vxc = v * math.cos(delta) - rho_f * phd * math.cos(ph)
        vyc = -v * math.sin(delta) + rho_f * phd * math.sin(ph)
    else:
        vxc, vyc = v * math.cos(delta), -v * math.sin(delta)
    assert vxc > 0.0
    yc = p.l0 * math.sin(beta) - rho_f * math.cos(ph)
    _, y0 = R.com_to_stance(p, (0.0, yc, vxc, vyc, ph, phd), beta, 0.0)
    c0, kp = R.torque_law(p, action)
    ax = _com_ax(p, y0, c0 - kp * phd)
    assert ax < 0.0
    assert s.failure == "reversed"
    assert s.t_stance > 0.0
    assert s.t_stance == pytest.approx(vxc / -ax, rel=1e-6)


def test_a_leg_1e300_rad_above_the_ground_falls_after_its_own_time():
    """beta = 1e-300 and a forward speed of 7.8e195 m/s: the leg angle reaches 0 (fell)
    beta / |theta_dot| = 9.5e-301 s after touchdown. On main: no_flight with t_stance 0
    (the hip speed squared overflowed to inf, the step to 0, and the leg at l0 read as a
    liftoff at the touchdown instant). The touchdown from the closed-form flight."""
    p = SLIPPERParams(m_f=78920.76084539584, m_b=135.77176300172508, r_c=0.0012223795407410511,
                      I=406.1056693337663, k=1513979350.018331, l0=0.4680328610477535,
                      g=17.944944449827968, hip_mode="p", hip_gain=779065.9864326888,
                      phi_dot_des=6.268625202266898)
    state = [0.00680852555835063, 7.803156061384166e+195, 2.3221798099383077,
             -5.932164851068988]
    beta = 1e-300
    s = SLIPPER(p).stride(state, [beta])
    M = p.m_f + p.m_b
    rho_f = p.m_b * p.r_c / M
    y, vx, ph0, w = state

    def hip(t):
        return y - 0.5 * p.g * t * t + rho_f * np.cos(ph0 + w * t) - p.l0 * math.sin(beta)
    t_hi = math.sqrt(2 * (y + rho_f) / p.g)
    grid = np.linspace(0.0, t_hi, 100_001)
    i = int(np.argmax(hip(grid) <= 0.0))
    t_td = brentq(hip, grid[i - 1], grid[i], xtol=1e-16)
    ph = ph0 + w * t_td
    vyf = -p.g * t_td - rho_f * w * math.sin(ph)
    thd = (vyf * math.cos(beta)) / p.l0  # (vx_hip sin(beta) ~ 1e-105: nothing)
    assert thd < 0.0
    assert s.failure == "fell"
    assert s.t_stance == pytest.approx(beta / -thd, rel=1e-6)


# --- closed-form flights the kernel gave up on ---------------------------------------------
def test_a_body_below_the_ground_at_the_apex_has_fallen():
    """phi_dot = -2.2e94 rad/s and the body 1.4 mm below the ground at the apex: fell at
    the apex (the first event in time), whatever the spin (on main: integration_failed, the
    touchdown search over 1e93 pendulum turns gave up)."""
    p = SLIPPERParams(m_f=17.495843567153344, m_b=3.1044326211939985, r_c=0.025120968898011773,
                      I=1.8494018033316721, k=18394.649129936126, l0=0.5834677592842975,
                      g=0.8379698810546158, hip_mode="constant",
                      hip_torque=0.007416161321448708)
    state = [0.004068898381451841, -4.199784365454456e-08, -1.3096061520633804,
             -2.1577171595791894e+94]
    rho_b = p.m_f * p.r_c / (p.m_f + p.m_b)
    assert state[0] - rho_b * math.cos(state[2]) < 0.0  # the body below the ground
    s = SLIPPER(p).stride(state, [5.900727121821156e-08])
    assert s.failure == "fell" and math.isnan(s.t_stance)


@pytest.mark.parametrize("p, state, action, ground", [
    # phi = 4758 rad at the apex, beta ~ pi: a touchdown with l_dot >= 0 -> no_touchdown
    (SLIPPERParams(m_f=25.99513102664047, m_b=5.238804871068728, r_c=0.009658534763673078,
                   I=0.0, k=1274.9333376672405, l0=0.2998944976280365, g=1.5355154967724833,
                   hip_mode="constant", hip_torque=-2.0119748543224865),
     [0.0037460450400733257, 0.2131418992059338, 4758.353529457929, 40.70694485353252],
     [3.141592653559108], 0.0023619253304192726),
    # phi = -5960 rad: a touchdown with l_dot < 0 and vx > 0, a stance
    (SLIPPERParams(m_f=0.3591940882475203, m_b=0.6320482263020888, r_c=0.36263923397131953,
                   I=0.01447363347945868, k=84.57524863758663, l0=0.5212880094450161,
                   g=1.3189461601912793, hip_mode="p", hip_gain=0.014849035015228634,
                   pitch_rate_action=True),
     [0.7280693637267728, 1.5529891943916946e-05, -5959.970168393843, -351.87361869318397],
     [1.379079757763252, 0.0017649269346850475], 0.0),
])
def test_an_apex_angle_of_thousands_of_radians_is_a_flight_like_any_other(p, state, action,
                                                                          ground):
    """The flight root search works on the phase modulo 2 pi (on main: its nudge past a
    piece boundary was below the phase's round-off, 64 times: integration_failed). The
    touchdown and what it starts, from a dense closed-form scan and brentq."""
    M = p.m_f + p.m_b
    rho_f, rho_b = p.m_b * p.r_c / M, p.m_f * p.r_c / M
    y, vx, ph0, w = state
    ya = y - ground
    beta = action[0]

    def hip(t):
        return ya - 0.5 * p.g * t * t + rho_f * np.cos(ph0 + w * t) - p.l0 * math.sin(beta)

    def body(t):
        return ya - 0.5 * p.g * t * t - rho_b * np.cos(ph0 + w * t)
    t_hi = math.sqrt(2 * (ya + rho_f) / p.g)
    grid = np.linspace(0.0, t_hi, 400_001)
    assert hip(grid[0]) > 0.0
    i = int(np.argmax(hip(grid) <= 0.0))
    t_td = brentq(hip, grid[i - 1], grid[i], xtol=1e-16)
    assert np.all(body(grid[:i]) > 0.0)
    ph = ph0 + w * t_td
    vxf = vx + rho_f * w * math.cos(ph)
    vyf = -p.g * t_td - rho_f * w * math.sin(ph)
    ld = -vxf * math.cos(beta) + vyf * math.sin(beta)
    s = SLIPPER(p).stride(state, action, ground=ground)
    if ld >= 0.0:
        assert s.failure == "no_touchdown"
    else:
        assert vx > 0.0
        assert s.failure != "integration_failed" or s.t_stance > 0.0
        assert math.isfinite(s.t_stance) and s.t_stance > 0.0  # a stance began


def test_a_reversal_whose_time_underflows_is_after_touchdown_all_the_same():
    """COM speed 1.1e-299 m/s and a P-law torque of 2.7e75 N m: the reversal comes
    vx_c / |a_x| ~ 1e-376 s after touchdown, below the smallest double. It is reported as
    5e-324 s (t_stance = 0 stays 'at the touchdown instant', where the decision rules put
    a COM vx <= 0). On main: 0.0. vx_c and a_x from the closed-form touchdown and the sympy
    equations."""
    p = SLIPPERParams(m_f=0.05997371704971233, m_b=0.5899812861236851,
                      r_c=0.0015451348668895065, I=0.0018778662619783966,
                      k=2156.5776892226963, l0=0.10371666204765462, g=14.222799785868235,
                      hip_mode="p", hip_gain=0.0052716207272996175, pitch_rate_action=True)
    state = [1.0938065988717836e-299, 0.8825423820660176, -1.3084357309078873,
             -33.239322784422995]
    action = [1.3458693667958195, 5.093707889637968e+77]
    s = SLIPPERTouchdown(p, speed=None, velocity="com").stride(state, action)
    v, delta, ph, phd = state
    rho_f = p.m_b * p.r_c / (p.m_f + p.m_b)
    vxc, vyc = v * math.cos(delta), -v * math.sin(delta)
    beta = action[0]
    _, y0 = R.com_to_stance(p, (0.0, p.l0 * math.sin(beta) - rho_f * math.cos(ph), vxc, vyc,
                                ph, phd), beta, 0.0)
    c0, kp = R.torque_law(p, action)
    ax = _com_ax(p, y0, c0 - kp * phd)
    assert vxc > 0.0 and ax < 0.0
    assert math.log10(vxc) - math.log10(-ax) < -324.0  # t* < 1e-324: rounds to 0
    assert s.failure == "reversed" and s.t_stance == 5e-324


def test_a_stance_whose_event_values_overflow_fails_instead_of_hanging():
    """The full fuzz (block 66 of SLIPPER/apex/constant) hung both workers: a grazing leg
    (beta = 2.7e-4) and vx = 1.8e154 m/s, a speed whose square overflows. Once the hip
    speed was computed without overflow (hypot) the stance ran, its event rates
    overflowed to inf - inf = NaN, and the Bernstein root isolation subdivided NaN
    coefficients down to 2^40 leaves. A stance whose event values are not finite is
    integration_failed (a number became infinite); it ends at once."""
    p = SLIPPERParams(m_f=0.003324684875814162, m_b=0.015257278687567424,
                      r_c=0.20801279500161815, I=2.6039795747622024e-05, k=15.88134405074648,
                      l0=0.3296936336499842, g=8.57913907253982, hip_mode="constant",
                      hip_torque=0.0036305373712250577)
    state = np.array([28.775989962408083, 1.7938908283238125e+154, -2.9829977497376894,
                      -7.292783536041758])
    action = np.array([0.0002699139808223385])
    with np.errstate(over="ignore"):
        assert state[1] ** 2 == np.inf  # the squares of the speed are beyond float64
    model = SLIPPER(p)
    model.stride(state, action, ground=0.041293681352302616)  # warm
    t0 = time.thread_time()
    s = model.stride(state, action, ground=0.041293681352302616)
    assert time.thread_time() - t0 < 0.05
    assert s.failure == "integration_failed"
    # bisection and the explicit bound: the same stride at an ordinary speed is decided
    s = model.stride(np.array([state[0], 3.0, state[2], state[3]]), action,
                     ground=0.041293681352302616)
    assert s.failure in FAILURES or s.failure is None
