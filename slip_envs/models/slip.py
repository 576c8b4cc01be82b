"""SLIP: the spring-loaded inverted pendulum (MODELS.md, "SLIP"; notes §3.1).

A point mass m on a massless spring leg of stiffness k and rest length l0. In flight
the mass is ballistic. Touchdown happens when the hip height above the ground equals
l0·sin β while descending, β being the touchdown angle *from the ground* with the foot
ahead of the hip (β = π/2 is a vertical leg). Peers that measure from the vertical
(e.g. the vibly library's ``angle_of_attack``) use π/2 − β. Liftoff happens when the
leg is back at rest length while extending.

Stance is integrated in Cartesian coordinates relative to the foot (equivalent to the
polar equations of MODELS.md, l̈ = lθ̇² − (k/m)(l − l0) − g sin θ and
θ̈ = −(g cos θ + 2 l̇ θ̇)/l, without their trigonometry):

    r̈ = (k/m)(l0/|r| − 1) r − g ŷ,      r = (x, y) of the mass relative to the foot,

with order-12 Gragg–Bulirsch–Stoer steps (see ``_integrators``) and Newton on the last
step length for the liftoff event. Flight is exact.

Sections:
- :class:`SLIP`, the apex section: state (y, vx), the apex height above the ground of
  the last stance [m] and the forward speed [m/s]. Energy ½ m vx² + m g y is conserved,
  so the 2-D apex map has a trivial multiplier 1.
- :class:`SLIPTouchdown`, the touchdown section (the source code's choice): state δ,
  the angle of the velocity below the horizontal at touchdown [rad], at a given
  touchdown speed v [m/s].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from slip_envs.models._integrators import N_STAGES, NEVILLE, STEP_SEQUENCE
from slip_envs.models.base import (
    CODE_FELL,
    CODE_INTEGRATION_FAILED,
    CODE_NO_FLIGHT,
    CODE_NO_LIFTOFF,
    CODE_NO_TOUCHDOWN,
    CODE_OK,
    CODE_REVERSED,
    FAILURE_CODES,
    Stride,
    Trajectory,
    as_vector,
    check_positive,
)

# --- integration settings ---------------------------------------------------------
STEPS_PER_HALF_PERIOD = 6  #: macro steps per half period π·sqrt(m/k) of the leg spring ...
STIFF_REFERENCE = 25.0  #: ... for legs at least this stiff, k l0/(m g) [dimensionless];
# softer legs compress deeper (~ l0 / (k l0/(m g))) into the nonlinear l0/|r| range,
# so they get STEPS_PER_HALF_PERIOD·sqrt(STIFF_REFERENCE / (k l0/(m g))) steps
STANCE_CAP_HALF_PERIODS = 40.0  #: stance time cap, in half periods: beyond it, no_liftoff
EVENT_MAX_ITER = 40  #: Newton/bisection iterations for the liftoff time
EVENT_TOL = 1e-15  #: relative tolerance on the leg length at liftoff
TAYLOR_LIMIT = 1e-4  #: finish the event with a Taylor step once ω·|Δt| is below this
RECORD_SAMPLES = 60  #: samples per phase in record=True trajectories

# kernel input errors (negative codes: raised as ValueError by the wrappers)
_BAD_STATE = -1
_BAD_ACTION = -2
_BAD_GROUND = -3


@dataclass(frozen=True)
class SLIPParams:
    """SLIP parameters in SI units. Defaults: the human runner of Seyfarth et al. (2002).

    Attributes:
        m: mass [kg]. k: leg stiffness [N/m]. l0: leg rest length [m].
        g: gravitational acceleration [m/s²].
    """

    m: float = 80.0
    k: float = 20_000.0
    l0: float = 1.0
    g: float = 9.81

    def __post_init__(self) -> None:
        check_positive(self, "m", "k", "l0", "g")

    @property
    def omega(self) -> float:
        """Natural frequency of the leg spring sqrt(k/m) [rad/s]."""
        return math.sqrt(self.k / self.m)

    @property
    def relative_stiffness(self) -> float:
        """k l0 / (m g), dimensionless (Blickhan; Seyfarth et al. 2002)."""
        return self.k * self.l0 / (self.m * self.g)


# --- compiled kernels ---------------------------------------------------------------
@njit(cache=True)
def _gbs_step(x, y, vx, vy, h, w2, l0, g, table):
    """One GBS step of size h of r̈ = w2 (l0/|r| − 1) r − g ŷ. Returns the new state."""
    # f(z0) is shared by every member of the step sequence
    r0 = math.sqrt(x * x + y * y)
    s0 = w2 * (l0 / r0 - 1.0)
    ax0 = s0 * x
    ay0 = s0 * y - g
    for j in range(N_STAGES):
        n = STEP_SEQUENCE[j]
        hs = h / n
        # z_prev = z0, z_cur = z0 + hs f(z0)
        px, py, pvx, pvy = x, y, vx, vy
        cx = x + hs * vx
        cy = y + hs * vy
        cvx = vx + hs * ax0
        cvy = vy + hs * ay0
        for _ in range(n - 1):
            r = math.sqrt(cx * cx + cy * cy)
            s = w2 * (l0 / r - 1.0)
            nx = px + 2.0 * hs * cvx
            ny = py + 2.0 * hs * cvy
            nvx = pvx + 2.0 * hs * (s * cx)
            nvy = pvy + 2.0 * hs * (s * cy - g)
            px, py, pvx, pvy = cx, cy, cvx, cvy
            cx, cy, cvx, cvy = nx, ny, nvx, nvy
        table[j, 0, 0] = cx
        table[j, 0, 1] = cy
        table[j, 0, 2] = cvx
        table[j, 0, 3] = cvy
        for kk in range(1, j + 1):
            c = NEVILLE[j, kk]
            for i in range(4):
                table[j, kk, i] = table[j, kk - 1, i] + (table[j, kk - 1, i]
                                                         - table[j - 1, kk - 1, i]) * c
    last = N_STAGES - 1
    return table[last, last, 0], table[last, last, 1], table[last, last, 2], table[last, last, 3]


@njit(cache=True)
def _hermite_root(x0, y0, vx0, vy0, x1, y1, vx1, vy1, l0, h):
    """First guess of the liftoff step length in (0, h): the root of the cubic Hermite
    interpolant of g = |r| − l0 through both ends of the bracketing step."""
    r0 = math.sqrt(x0 * x0 + y0 * y0)
    r1 = math.sqrt(x1 * x1 + y1 * y1)
    g0 = r0 - l0
    g1 = r1 - l0
    d0 = h * (x0 * vx0 + y0 * vy0) / r0
    d1 = h * (x1 * vx1 + y1 * vy1) / r1
    s = g0 / (g0 - g1)  # secant start, in (0, 1]
    for _ in range(8):
        s2 = s * s
        s3 = s2 * s
        p = ((2 * s3 - 3 * s2 + 1) * g0 + (s3 - 2 * s2 + s) * d0
             + (-2 * s3 + 3 * s2) * g1 + (s3 - s2) * d1)
        dp = ((6 * s2 - 6 * s) * g0 + (3 * s2 - 4 * s + 1) * d0
              + (-6 * s2 + 6 * s) * g1 + (3 * s2 - 2 * s) * d1)
        if dp <= 0.0:
            break
        s_new = s - p / dp
        if not (0.0 < s_new <= 1.0):
            break
        s = s_new
    return s * h


@njit(cache=True)
def _stance(x, y, vx, vy, w2, l0, g, h_macro, t_cap):
    """Integrate stance from touchdown (|r| = l0) to liftoff (|r| = l0, extending).

    Returns (code, t_stance, x, y, vx, vy) at liftoff, positions relative to the foot.
    """
    omega = math.sqrt(w2)
    table = np.empty((N_STAGES, N_STAGES, 4))
    # A massless leg cannot pull: if it would extend at once there is no stance.
    if x * vx + y * vy >= 0.0:
        return CODE_OK, 0.0, x, y, vx, vy
    t = 0.0
    n_max = int(t_cap / h_macro) + 1
    for _ in range(n_max):
        nx, ny, nvx, nvy = _gbs_step(x, y, vx, vy, h_macro, w2, l0, g, table)
        if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nvx)
                and math.isfinite(nvy)):
            return CODE_INTEGRATION_FAILED, t, x, y, vx, vy
        # liftoff first: past it the step's end is no longer the mass's motion, so a
        # failure is judged at the liftoff state (below), not there
        if nx * nx + ny * ny < l0 * l0:
            if ny <= 0.0 or nvx <= 0.0:
                if ny <= 0.0 and nvx <= 0.0:
                    # both inside this step: the reason is the one that happened first
                    lo = 0.0
                    hi = h_macro
                    for _it in range(EVENT_MAX_ITER):
                        mid = 0.5 * (lo + hi)
                        mx, my, mvx, mvy = _gbs_step(x, y, vx, vy, mid, w2, l0, g, table)
                        if my <= 0.0 or mvx <= 0.0:
                            hi = mid
                            nx, ny, nvx, nvy = mx, my, mvx, mvy
                        else:
                            lo = mid
                if ny <= 0.0:
                    return CODE_FELL, t + h_macro, nx, ny, nvx, nvy
                return CODE_REVERSED, t + h_macro, nx, ny, nvx, nvy
        else:
            # liftoff inside (t, t + h_macro]: safeguarded Newton on the step length
            lo = 0.0
            hi = h_macro
            hstep = _hermite_root(x, y, vx, vy, nx, ny, nvx, nvy, l0, h_macro)
            ex, ey, evx, evy = _gbs_step(x, y, vx, vy, hstep, w2, l0, g, table)
            for _it in range(EVENT_MAX_ITER):
                r = math.sqrt(ex * ex + ey * ey)
                gval = r - l0
                if gval >= 0.0:
                    hi = hstep
                else:
                    lo = hstep
                if abs(gval) <= EVENT_TOL * l0:
                    break
                dg = (ex * evx + ey * evy) / r
                if dg > 0.0 and abs(gval) < TAYLOR_LIMIT * dg / omega:
                    # close enough: a third-order Taylor step in time lands on the event
                    dt = -gval / dg
                    sr = w2 * (l0 / r - 1.0)
                    ax = sr * ex
                    ay = sr * ey - g
                    ds = -w2 * l0 * dg / (r * r)  # d/dt of sr
                    jx = sr * evx + ds * ex
                    jy = sr * evy + ds * ey
                    ex += dt * (evx + dt * (0.5 * ax + dt * jx / 6.0))
                    ey += dt * (evy + dt * (0.5 * ay + dt * jy / 6.0))
                    evx += dt * (ax + 0.5 * dt * jx)
                    evy += dt * (ay + 0.5 * dt * jy)
                    hstep += dt
                    break
                hnew = hstep - gval / dg if dg > 0.0 else 0.5 * (lo + hi)
                if not (lo < hnew < hi):
                    hnew = 0.5 * (lo + hi)
                if hnew == hstep:
                    break
                hstep = hnew
                ex, ey, evx, evy = _gbs_step(x, y, vx, vy, hstep, w2, l0, g, table)
            if not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(evx)
                    and math.isfinite(evy) and math.isfinite(hstep)):
                return CODE_INTEGRATION_FAILED, t, x, y, vx, vy
            if ey <= 0.0:
                return CODE_FELL, t + hstep, ex, ey, evx, evy
            if evx <= 0.0:
                return CODE_REVERSED, t + hstep, ex, ey, evx, evy
            return CODE_OK, t + hstep, ex, ey, evx, evy
        x, y, vx, vy = nx, ny, nvx, nvy
        t += h_macro
    return CODE_NO_LIFTOFF, t, x, y, vx, vy


@njit(cache=True)
def _apex_stride(y_apex, vx_apex, beta, ground, w2, l0, g, h_macro, t_cap):
    """Apex → apex. Returns (code, y', vx', t_stance, t_flight, stride_length,
    x_td, t_fall, x_lo, y_lo, vx_lo, vy_lo); x/y relative to the foot."""
    nan = math.nan
    if not (math.isfinite(y_apex) and math.isfinite(vx_apex)):
        return _BAD_STATE, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return _BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
    if not math.isfinite(ground):
        return _BAD_GROUND, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
    sb = math.sin(beta)
    cb = math.cos(beta)
    drop = y_apex - ground - l0 * sb  # fall height from apex to touchdown [m]
    if drop < 0.0:
        return CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
    if vx_apex <= 0.0:
        return CODE_REVERSED, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
    t_fall = math.sqrt(2.0 * drop / g)
    vy_td = -g * t_fall
    x_td = -l0 * cb
    code, t_st, x, y, vx, vy = _stance(x_td, l0 * sb, vx_apex, vy_td, w2, l0, g, h_macro, t_cap)
    if code != CODE_OK:
        return code, nan, nan, t_st, nan, nan, x_td, t_fall, x, y, vx, vy
    if vy <= 0.0:
        return CODE_NO_FLIGHT, nan, nan, t_st, nan, nan, x_td, t_fall, x, y, vx, vy
    t_rise = vy / g
    y_next = y + 0.5 * vy * t_rise
    length = vx_apex * t_fall + (x - x_td) + vx * t_rise
    if not (math.isfinite(y_next) and math.isfinite(length) and math.isfinite(t_rise)):
        return CODE_INTEGRATION_FAILED, nan, nan, t_st, nan, nan, x_td, t_fall, x, y, vx, vy
    return (CODE_OK, y_next, vx, t_st, t_fall + t_rise, length, x_td, t_fall, x, y, vx, vy)


@njit(cache=True)
def _touchdown_stride(delta, speed, beta, w2, l0, g, h_macro, t_cap):
    """Touchdown → touchdown on flat ground. Returns (code, delta', t_stance, t_flight,
    stride_length, x_lo, y_lo, vx_lo, vy_lo)."""
    nan = math.nan
    if not math.isfinite(delta):
        return _BAD_STATE, nan, nan, nan, nan, nan, nan, nan, nan
    if not (math.isfinite(beta) and 0.0 < beta < math.pi):
        return _BAD_ACTION, nan, nan, nan, nan, nan, nan, nan, nan
    vx = speed * math.cos(delta)
    vy = -speed * math.sin(delta)
    if vx <= 0.0:
        return CODE_REVERSED, nan, nan, nan, nan, nan, nan, nan, nan
    if vy > 0.0:  # ascending: the hip cannot reach touchdown height from above
        return CODE_NO_TOUCHDOWN, nan, nan, nan, nan, nan, nan, nan, nan
    sb = math.sin(beta)
    x_td = -l0 * math.cos(beta)
    code, t_st, x, y, vxl, vyl = _stance(x_td, l0 * sb, vx, vy, w2, l0, g, h_macro, t_cap)
    if code != CODE_OK:
        return code, nan, t_st, nan, nan, x, y, vxl, vyl
    if vyl <= 0.0:
        return CODE_NO_FLIGHT, nan, t_st, nan, nan, x, y, vxl, vyl
    # flight from liftoff height y to touchdown height l0 sin(beta), descending
    drop = y + 0.5 * vyl * vyl / g - l0 * sb
    if drop < 0.0:
        return CODE_NO_TOUCHDOWN, nan, t_st, nan, nan, x, y, vxl, vyl
    vy_td = math.sqrt(2.0 * g * drop)
    t_fl = (vyl + vy_td) / g
    delta_next = math.atan2(vy_td, vxl)
    length = (x - x_td) + vxl * t_fl
    return CODE_OK, delta_next, t_st, t_fl, length, x, y, vxl, vyl


@njit(cache=True)
def _stance_samples(x, y, vx, vy, t_stance, n, w2, l0, g):
    """Dense stance samples at n+1 equally spaced times over [0, t_stance]."""
    table = np.empty((N_STAGES, N_STAGES, 4))
    out = np.empty((n + 1, 4))
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = x, y, vx, vy
    h = t_stance / n
    for i in range(n):
        x, y, vx, vy = _gbs_step(x, y, vx, vy, h, w2, l0, g, table)
        out[i + 1, 0], out[i + 1, 1], out[i + 1, 2], out[i + 1, 3] = x, y, vx, vy
    return out


def _ground(ground) -> float:
    """``ground`` as a float, or ValueError (finiteness is checked in the kernel)."""
    if isinstance(ground, (int, float, np.integer, np.floating)) and not isinstance(ground, bool):
        return float(ground)
    raise ValueError(f"ground must be a finite height [m], got {ground!r}")


def _raise_input_error(code: int, state, action, ground, names) -> None:
    if code == _BAD_STATE:
        raise ValueError(f"state ({', '.join(names)}) must be finite, got {list(state)}")
    if code == _BAD_ACTION:
        raise ValueError(
            f"beta (touchdown angle from the ground) must be finite and in (0, pi) rad, "
            f"got {list(np.atleast_1d(action))}"
        )
    raise ValueError(f"ground must be a finite height [m], got {ground!r}")


class _SLIPBase:
    """What both SLIP sections share: parameters, integration step, energy."""

    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, params: SLIPParams | None = None,
                 stance_time_cap: float | None = None) -> None:
        """``stance_time_cap`` [s]: a stance still running after it is ``no_liftoff``
        (default: STANCE_CAP_HALF_PERIODS half periods of the leg spring)."""
        if params is None:
            params = SLIPParams()
        if not isinstance(params, SLIPParams):
            raise ValueError(f"params must be a SLIPParams, got {type(params).__name__}")
        self.params = params
        self._w2 = params.k / params.m
        self._l0 = params.l0
        self._g = params.g
        half_period = math.pi / params.omega
        softness = max(1.0, math.sqrt(STIFF_REFERENCE / params.relative_stiffness))
        self._h = half_period / math.ceil(STEPS_PER_HALF_PERIOD * softness)
        if stance_time_cap is None:
            stance_time_cap = STANCE_CAP_HALF_PERIODS * half_period
        if not (isinstance(stance_time_cap, (int, float)) and math.isfinite(stance_time_cap)
                and stance_time_cap > 0):
            raise ValueError(f"stance_time_cap must be a finite time > 0 s, got {stance_time_cap!r}")
        self._t_cap = float(stance_time_cap)

    def _beta(self, action) -> float:
        if type(action) is np.ndarray and action.shape == (1,):
            return float(action[0])
        return float(as_vector(action, 1, "action", self.action_names)[0])

    def __getstate__(self):
        return {"params": self.params, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["stance_time_cap"])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    def _trajectory(self, x_foot, y_foot, x_td, y_td, vx_td, vy_td, t_stance, t_before,
                    lo, t_after) -> Trajectory:
        """Dense samples: flight (before) → stance → flight (after), in the world frame
        with the foot at (x_foot, y_foot). ``x_td, y_td`` (touchdown) and ``lo`` (liftoff
        x, y, vx, vy) are relative to the foot. Columns x, y, vx, vy of the mass."""
        p = self.params
        n = RECORD_SAMPLES
        g = p.g
        ts, qs, phase = [], [], []
        # flight before touchdown, ending at the touchdown point
        tb = np.linspace(0.0, t_before, n) if t_before > 0 else np.zeros(1)
        tau = tb - t_before  # time relative to touchdown (<= 0)
        xb = x_foot + x_td + vx_td * tau
        yb = y_foot + y_td + vy_td * tau - 0.5 * g * tau**2
        ts.append(tb)
        qs.append(np.column_stack([xb, yb, np.full_like(tb, vx_td), vy_td - g * tau]))
        phase.append(np.zeros_like(tb))
        if t_stance > 0:
            st = _stance_samples(x_td, y_td, vx_td, vy_td, t_stance, n, self._w2, p.l0, g)
            st = st.copy()
            st[:, 0] += x_foot
            st[:, 1] += y_foot
            ts.append(t_before + np.linspace(0.0, t_stance, n + 1))
            qs.append(st)
            phase.append(np.ones(n + 1))
        x_lo, y_lo, vx_lo, vy_lo = lo
        ta = np.linspace(0.0, t_after, n)
        ts.append(t_before + t_stance + ta)
        qs.append(np.column_stack([x_foot + x_lo + vx_lo * ta,
                                   y_foot + y_lo + vy_lo * ta - 0.5 * g * ta**2,
                                   np.full_like(ta, vx_lo), vy_lo - g * ta]))
        phase.append(np.zeros_like(ta))
        traj = Trajectory(t=np.concatenate(ts), q=np.concatenate(qs),
                          names=("x", "y", "vx", "vy"), phase=np.concatenate(phase),
                          foot=(float(x_foot), float(y_foot)),
                          events={"touchdown": float(t_before),
                                  "liftoff": float(t_before + t_stance)})
        traj.ground = float(y_foot)
        return traj


class SLIP(_SLIPBase):
    """SLIP on the apex section: state (y, vx), action (beta,).

    ``stride(state, action, ground=0.0)`` runs apex → touchdown → stance → liftoff →
    apex. ``ground`` is the height [m] of the next stance's ground relative to the
    ground that ``state``'s y is measured from; the returned y is measured from the
    new stance's ground. ``info`` holds stride_length [m], energy [J] (relative to the
    new ground), and the touchdown and liftoff states relative to the foot.
    """

    state_names = ("y", "vx")

    def energy(self, state) -> float:
        """Mechanical energy ½ m vx² + m g y [J] of an apex state."""
        y, vx = as_vector(state, 2, "state", self.state_names)
        return 0.5 * self.params.m * vx * vx + self.params.m * self.params.g * y

    def state_from_energy(self, y: float, energy: float) -> np.ndarray:
        """The apex state (y, vx) with the given height [m] and energy [J]."""
        p = self.params
        ke = energy - p.m * p.g * y
        if not ke > 0.0:
            raise ValueError(f"energy {energy} J is too low for an apex at y = {y} m")
        return np.array([y, math.sqrt(2.0 * ke / p.m)])

    def stride(self, state, action, *, ground: float = 0.0, record: bool = False) -> Stride:
        """One apex-to-apex stride. Failures are data (``Stride.failure``)."""
        if not (type(state) is np.ndarray and state.shape == (2,)):
            state = as_vector(state, 2, "state", self.state_names)
        if type(action) is np.ndarray and action.shape == (1,):
            beta = float(action[0])
        else:
            beta = self._beta(action)
        if type(ground) is not float:
            ground = _ground(ground)
        y0, vx0 = state.tolist()
        r = _apex_stride(y0, vx0, beta, ground, self._w2, self._l0, self._g, self._h,
                         self._t_cap)
        code = r[0]
        if code != CODE_OK:
            if code < 0:
                _raise_input_error(code, state, action, ground, self.state_names)
            return Stride(np.full(2, np.nan), FAILURE_CODES[code], r[3], r[4],
                          {"t_fall": r[7], "liftoff": r[8:12]})
        p = self.params
        info = {"stride_length": r[5], "energy": 0.5 * p.m * r[2] * r[2] + p.m * p.g * r[1],
                "t_fall": r[7], "liftoff": r[8:12]}
        new = np.array(r[1:3])
        traj = None
        if record:
            sb, cb = math.sin(beta), math.cos(beta)
            traj = self._trajectory(
                x_foot=state[1] * r[7] + p.l0 * cb, y_foot=ground, x_td=-p.l0 * cb,
                y_td=p.l0 * sb, vx_td=state[1], vy_td=-p.g * r[7], t_stance=r[3],
                t_before=r[7], lo=r[8:12], t_after=r[4] - r[7])
        return Stride(new, None, r[3], r[4], info, traj)


class SLIPTouchdown(_SLIPBase):
    """SLIP on the touchdown section at a fixed touchdown speed: state (delta,).

    delta is the angle of the velocity below the horizontal at touchdown [rad]; the
    touchdown speed ``speed`` [m/s] is the same every stride on flat ground (energy
    conservation). This is the section of the notes' source code.
    """

    state_names = ("delta",)
    #: the section fixes the touchdown speed, so the 1-D state has no energy direction
    #: (no trivial multiplier): energy is a parameter of the section, not a state function
    conserves_energy = False

    def __init__(self, params: SLIPParams | None = None, speed: float = 5.0,
                 stance_time_cap: float | None = None) -> None:
        super().__init__(params, stance_time_cap)
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a finite touchdown speed > 0 m/s, got {speed!r}")
        self.speed = float(speed)

    def __getstate__(self):
        return {"params": self.params, "speed": self.speed, "stance_time_cap": self._t_cap}

    def __setstate__(self, d):
        self.__init__(d["params"], d["speed"], d["stance_time_cap"])

    def energy(self, state, beta: float) -> float:
        """Energy [J] of the gait at touchdown, hip at l0 sin(beta) above the ground:
        ½ m v² + m g l0 sin(beta). It depends on the action, not on the state δ."""
        p = self.params
        return 0.5 * p.m * self.speed**2 + p.m * p.g * p.l0 * math.sin(float(beta))

    def stride(self, state, action, *, ground: float = 0.0, record: bool = False) -> Stride:
        """One touchdown-to-touchdown stride on flat ground."""
        if ground != 0.0:
            raise ValueError("SLIPTouchdown is defined on flat ground only: ground must be 0")
        s = state if (type(state) is np.ndarray and state.shape == (1,)) else as_vector(
            state, 1, "state", self.state_names)
        beta = self._beta(action)
        p = self.params
        r = _touchdown_stride(float(s[0]), self.speed, beta, self._w2, self._l0, self._g,
                              self._h, self._t_cap)
        code = r[0]
        if code < 0:
            _raise_input_error(code, s, action, ground, self.state_names)
        info = {"liftoff": (r[5], r[6], r[7], r[8])}
        if code != CODE_OK:
            return Stride(np.full(1, np.nan), FAILURE_CODES[code], r[2], r[3], info)
        info["stride_length"] = r[4]
        info["energy"] = self.energy(s, beta)
        traj = None
        if record:
            sb, cb = math.sin(beta), math.cos(beta)
            traj = self._trajectory(
                x_foot=p.l0 * cb, y_foot=0.0, x_td=-p.l0 * cb, y_td=p.l0 * sb,
                vx_td=self.speed * math.cos(s[0]), vy_td=-self.speed * math.sin(s[0]),
                t_stance=r[2], t_before=0.0, lo=r[5:9], t_after=r[3])
        return Stride(np.array([r[1]]), None, r[2], r[3], info, traj)
