"""The fuzz table: one entry per model and mode.

An entry (:class:`Case`) says how to build a model with random parameters, how to draw
valid states and actions for it, and which independent checks apply: a closed-form
energy where the stride conserves it, a scipy reference adapter (``references``), a
closed-form flight check (``oracle``). Adding a model is adding one entry to
:data:`CASES`; an entry whose model is not (yet) exported by ``slip_envs.models`` is
listed as unavailable and skipped (the spoked-runner entries at the end).

Parameter ranges (log-uniform, several decades): l0 in [0.1, 10] m, g in [0.5, 50]
m/s^2, masses in [1e-2, 1e3] kg, relative stiffness k l0/(M g) in [2, 1e3], SLIPPER
m_f/m_b in [1e-3, 1e3]; speeds up to 10 omega l0 with omega = sqrt(k/M), pendulum rates
up to a few hundred sqrt(g/l0); grazing, exactly-on-threshold and absurd (1e200) values
mixed in (``sampling``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import oracle, references, references_spoked
from . import sampling as S
from .checks import TOKEN_TEXT, kernel_tokens

Rng = np.random.Generator


@dataclass
class Built:
    """A model with its random parameters, and what the checks need to know about it.

    Attributes:
        model: the model instance.
        src: Python source that constructs it (for reproducers).
        units: the natural unit of each state coordinate (l0, sqrt(g l0), 1 rad, ...).
        weight: M g [N] (energies on a new ground: E' + M g ground).
        energy_unit: M g l0 [J], the floor of the energy tolerance's scale.
        u: the block's natural units.
        bins: diagnostic labels of the parameters (e.g. the m_f/m_b decade).
        extra: what the samplers and oracles of the entry share.
    """

    model: Any
    src: str
    units: np.ndarray
    weight: float
    energy_unit: float
    u: S.Units
    bins: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


Sample = tuple[np.ndarray, np.ndarray, np.ndarray | None]
Oracle = Callable[[Built, np.ndarray, np.ndarray, float, dict], tuple[str, str]]


@dataclass(frozen=True)
class Case:
    """One model/mode of the fuzz table.

    Attributes:
        name: the table's row label, e.g. "SLIPPER/apex/p+rate".
        build: random parameters -> :class:`Built`.
        sample: (rng, built, n) -> (states (n, ns), actions (n, na), grounds (n,) or
            None if the stride has no ``ground``).
        angles: state coordinates compared modulo 2 pi.
        energy: (built, state, action) -> the section energy [J] of a state in its own
            frame; None if the case has no energy check.
        conserves: (built, action) -> whether this stride conserves energy (exactly
            periodic modes only); dissipative: energy may only go down (impacts).
        reference: a ``references`` adapter, or None.
        oracle: (built, state, action, ground, row) -> (status, message), status "ok",
            "ambiguous", "skip" or "anomaly"; ``cheap_oracle`` runs it on every stride,
            otherwise on a sample.
        requires: names that ``slip_envs.models`` must export for the case to run.
        starts_in_stance: a touchdown section (a no_touchdown then follows a stance).
        slow_reference: its reference takes about a second per stride (SLIPPER's
            lambdified equations), against milliseconds for the others; the reference
            phase runs these after the fast ones, so that the time budget is not spent
            on a few slow references while thousands of fast ones wait.
        keep_info: info keys the oracle reads (kept per stride).
        bad_ctor: extra calls (constructors, out-of-range strides) that must raise
            ValueError, as (label, source) pairs evaluated with the models' names in
            scope.
        bins: (built, states, actions) -> {bin name: labels per row}, diagnostics.
    """

    name: str
    build: Callable[[Rng], Built]
    sample: Callable[[Rng, Built, int], Sample]
    angles: tuple[int, ...] = ()
    energy: Callable[[Built, np.ndarray, np.ndarray], float] | None = None
    conserves: Callable[[Built, np.ndarray], bool] | None = None
    dissipative: bool = False
    reference: Callable[..., references.RefResult] | None = None
    oracle: Oracle | None = None
    cheap_oracle: bool = False
    requires: tuple[str, ...] = ()
    starts_in_stance: bool = False
    slow_reference: bool = False
    keep_info: tuple[str, ...] = ()
    bad_ctor: Callable[[Built], list[tuple[str, str]]] | None = None
    bins: Callable[[Built, np.ndarray, np.ndarray], dict[str, list[str]]] | None = None

    def available(self) -> str | None:
        """None if the models this case needs exist, else why not."""
        import slip_envs.models as models
        for name in self.requires:
            try:
                getattr(models, name)
            except (AttributeError, ImportError) as e:
                return f"slip_envs.models has no {name} ({type(e).__name__})"
        return None


def _models():
    import slip_envs.models as models
    return models


def _f(x: Any) -> float:
    return float(x)


def _oracle_tokens(want: frozenset[str] | None, row: dict, where: str) -> tuple[str, str]:
    if want is None:
        return "ambiguous", ""
    got = kernel_tokens(row["failure"], row["t_stance"])
    if want & got:
        return "ok", ""
    names = sorted({TOKEN_TEXT[t] for t in want} - ({"fell"} if "fell@flight" in want else set()))
    return "anomaly", (f"{where}: expected {' or '.join(names)}, model says "
                       f"{row['failure'] or 'success'} (t_stance {row['t_stance']!r})")


# ======================================================================================
# SLIP
# ======================================================================================
def _slip_params(rng: Rng):
    m = _models()
    u = S.random_units(rng)
    mass = _f(S.logu(rng, 1e-2, 1e3))
    k_rel = _f(S.logu(rng, 2.0, 1e3))
    p = m.SLIPParams(m=mass, k=k_rel * mass * u.g / u.l0, l0=u.l0, g=u.g)
    return p, u, k_rel


def _slip_build(rng: Rng) -> Built:
    m = _models()
    p, u, k_rel = _slip_params(rng)
    return Built(m.SLIP(p), f"SLIP({p!r})", np.array([u.l0, u.speed]), p.m * p.g,
                 p.m * p.g * p.l0, u, {"k l0/(m g)": _decade(k_rel)},
                 {"omega_l0": math.sqrt(p.k / p.m) * p.l0})


def _slip_sample(rng: Rng, b: Built, n: int) -> Sample:
    u = b.u
    beta = S.touchdown_angles()(rng, n)
    ground = S.ground_steps(u.l0)(rng, n)
    y = ground + u.l0 * np.sin(beta) + S.clearance(u.l0)(rng, n)
    vx = S.forward_speed(u.speed, b.extra["omega_l0"])(rng, n)
    return np.column_stack([y, vx]), beta[:, None], ground


def _slip_energy(b: Built, x: np.ndarray, a: np.ndarray) -> float:
    p = b.model.params
    return 0.5 * p.m * x[1] * x[1] + p.m * p.g * x[0]


def _slip_oracle(b, x, a, ground, row):
    p = b.model.params
    return _oracle_tokens(oracle.slip_apex_flight(float(x[0]), float(x[1]), float(a[0]), p.l0,
                                                  p.g, ground), row, "first flight")


def _slip_td_build(rng: Rng) -> Built:
    m = _models()
    p, u, k_rel = _slip_params(rng)
    w_l0 = math.sqrt(p.k / p.m) * p.l0
    speed = _f(w_l0 * S.logu(rng, 1e-3, 10.0) if rng.random() < 0.6
               else u.speed * S.logu(rng, 0.3, 10.0))
    return Built(m.SLIPTouchdown(p, speed=speed), f"SLIPTouchdown({p!r}, speed={speed!r})",
                 np.array([1.0]), p.m * p.g, p.m * p.g * p.l0, u,
                 {"k l0/(m g)": _decade(k_rel)})


def _slip_td_sample(rng: Rng, b: Built, n: int) -> Sample:
    return S.velocity_angle()(rng, n)[:, None], S.touchdown_angles()(rng, n)[:, None], None


def _slip_td_oracle(b, x, a, ground, row):
    p = b.model.params
    return _oracle_tokens(oracle.slip_touchdown_start(float(x[0]), b.model.speed, float(a[0]),
                                                      p.l0, p.g), row, "touchdown instant")


def _slip_td_bad_ctor(b: Built) -> list[tuple[str, str]]:
    p = repr(b.model.params)
    return [(f"speed={v}", f"SLIPTouchdown({p}, speed={v})")
            for v in ("float('nan')", "-1.0", "0.0", "True", "'1.0'", "float('inf')")]


def _decade(v: float) -> str:
    e = math.floor(math.log10(v))
    return f"1e{e}..1e{e + 1}"


# ======================================================================================
# Hopper
# ======================================================================================
def _hopper_build(vertical: str, control: str) -> Callable[[Rng], Built]:
    def build(rng: Rng) -> Built:
        m = _models()
        u = S.random_units(rng)
        mass = _f(S.logu(rng, 1e-2, 1e3))
        inertia = _f(mass * (u.l0 * S.logu(rng, 1e-2, 3.0)) ** 2)
        kw: dict[str, Any] = dict(m=mass, I=inertia, g=u.g, l0=u.l0, vertical=vertical,
                                  pitch_control=control)
        if vertical == "impulse":
            duty = _f(S.logu(rng, 1e-3, 0.999))
            period = _f(u.time * S.logu(rng, 1e-2, 10.0))
            kw.update(f=mass * u.g / duty, contact_time=duty * period)
        else:
            kw.update(omega_n=_f(u.rate * S.logu(rng, 0.5, 300.0)),
                      zeta=_f(S.mixture(rng, 1, [(0.6, S.uniform(0.0, 0.5)),
                                                 (0.1, S.const(0.0)),
                                                 (0.15, S.uniform(0.5, 0.99)),
                                                 (0.15, lambda r, k: 1.0 - S.logu(r, 1e-12,
                                                                                  1e-2, k))])[0]),
                      f=_f(0.0 if rng.random() < 0.1 else mass * u.g * S.logu(rng, 1e-3, 100.0)))
        if control == "continuous":
            kw.update(kp=_f(0.0 if rng.random() < 0.2 else
                            S.signed(rng, np.array([u.l0 * S.logu(rng, 1e-4, 1e2)]))[0]),
                      kd=_f(0.0 if rng.random() < 0.2 else
                            S.signed(rng, np.array([u.l0 * u.time * S.logu(rng, 1e-4, 1e2)]))[0]))
        p = m.HopperParams(**kw)
        units = [1.0, u.rate] + ([u.speed] if vertical == "spring" else [])
        return Built(m.Hopper(p), f"Hopper({p!r})", np.array(units), mass * u.g,
                     mass * u.g * u.l0, u)
    return build


def _hopper_sample(spring: bool) -> Callable[[Rng, Built, int], Sample]:
    def sample(rng: Rng, b: Built, n: int) -> Sample:
        u = b.u
        th = S.generic_value(1.0)(rng, n)
        om = S.generic_value(3.0 * u.rate)(rng, n)
        dx = S.mixture(rng, n, [(0.6, S.log_range(1e-4 * u.l0, u.l0, sign=True)),
                                (0.15, S.const(0.0)),
                                (0.15, S.uniform(-0.1 * u.l0, 0.1 * u.l0)),
                                (0.10, S.log_range(u.l0, 1e300 * u.l0, sign=True))])
        if not spring:
            return np.column_stack([th, om]), dx[:, None], None
        vy = S.mixture(rng, n, [(0.6, S.log_range(1e-2 * u.speed, 10 * u.speed)),
                                (0.05, S.const(0.0)),
                                (0.05, lambda r, k: -S.logu(r, 1e-15, 10.0, k) * u.speed),
                                (0.1, S.log_range(1e-300 * u.speed, 1e-6 * u.speed)),
                                (0.1, S.log_range(10 * u.speed, 1e200 * u.speed)),
                                (0.1, S.uniform(0.0, 3.0 * u.speed))])
        ground = S.ground_steps(u.l0)(rng, n)
        return np.column_stack([th, om, vy]), dx[:, None], ground
    return sample


def _hopper_energy(b: Built, x: np.ndarray, a: np.ndarray) -> float:
    p = b.model.params
    v_lo = 0.5 * p.g * (p.f * p.contact_time / (p.m * p.g) - p.contact_time)
    return 0.5 * p.m * v_lo ** 2 + 0.5 * p.I * x[1] ** 2 + p.m * p.g * p.l0


def _hopper_conserves(b: Built, a: np.ndarray) -> bool:
    """The impulse hopper's pitch energy is unchanged when the foot is under the COM all
    stance long: dx = 0 (and no continuous gains)."""
    p = b.model.params
    return float(a[0]) == 0.0 and (p.pitch_control == "discrete" or (p.kp == 0 and p.kd == 0))


# ======================================================================================
# SLIPPER
# ======================================================================================
SOURCE_LIKE = 0.3  #: share of SLIPPER blocks drawn near the source's configuration [-]


def _slipper_params(rng: Rng, hip: str, rate_action: bool):
    """Wide draws (log-uniform over decades), or, for a share SOURCE_LIKE of the blocks,
    draws near the source's configuration (m_f/m_b ~ 0.37, r_c ~ 0.57 l0, I ~ M (0.18
    l0)^2, k~ in 7..11 at g~ = 0.2): a heavy body far below the hip, where the pendulum
    moves the hip most (the COM -> hip distance m_b r_c / M is ~0.4 l0)."""
    m = _models()
    u = S.random_units(rng)
    m_b = _f(S.logu(rng, 1e-2, 1e3))
    if rng.random() < SOURCE_LIKE:
        ratio = _f(0.37 * S.logu(rng, 0.5, 2.0))
        M = m_b * (1.0 + ratio)
        r_c = _f(u.l0 * rng.uniform(0.3, 0.8))
        inertia = _f(M * (0.18 * u.l0) ** 2 * S.logu(rng, 1 / 3, 3.0))
        v_td = math.sqrt(u.g * u.l0 / 0.2)  # the touchdown speed of g~ = 0.2 [m/s]
        k = _f(rng.uniform(7.0, 11.0) * m_b * v_td ** 2 / u.l0 ** 2)
        k_rel = k * u.l0 / (M * u.g)
    else:
        ratio = _f(S.logu(rng, 1e-3, 1e3))
        M = m_b * (1.0 + ratio)
        k_rel = _f(S.logu(rng, 2.0, 1e3))
        k = k_rel * M * u.g / u.l0
        r_c = 0.0 if rng.random() < 0.08 else _f(u.l0 * S.logu(rng, 1e-3, 1.0))
        inertia = (0.0 if (rng.random() < 0.2 and r_c > 0)
                   else _f(M * u.l0 ** 2 * S.logu(rng, 1e-4, 1.0)))
    m_f = ratio * m_b
    kw: dict[str, Any] = dict(m_f=m_f, m_b=m_b, r_c=r_c, I=inertia, k=k, l0=u.l0, g=u.g,
                              hip_mode=hip)
    if hip == "constant":
        kw["hip_torque"] = _f(S.signed(rng, np.array([M * u.g * u.l0 * S.logu(rng, 1e-4, 1.0)]))[0])
    if hip == "p":
        kw["hip_gain"] = _f(M * u.l0 * u.speed * S.logu(rng, 1e-3, 1e2))
        kw["phi_dot_des"] = 0.0 if rng.random() < 0.3 else _f(S.signed(
            rng, np.array([u.rate * S.logu(rng, 1e-3, 1e2)]))[0])
        kw["pitch_rate_action"] = rate_action
    p = m.SLIPPERParams(**kw)
    bins = {"m_f/m_b": _decade(ratio), "k l0/(M g)": _decade(k_rel),
            "m_b r_c/(M l0)": "<0.1" if m_b * r_c / (M * u.l0) < 0.1 else ">=0.1"}
    return p, u, bins


def _slipper_build(hip: str, rate_action: bool, section: str) -> Callable[[Rng], Built]:
    def build(rng: Rng) -> Built:
        m = _models()
        p, u, bins = _slipper_params(rng, hip, rate_action)
        M = p.m_f + p.m_b
        w_l0 = math.sqrt(p.k / M) * p.l0
        extra = {"omega_l0": w_l0, "pd": oracle.Pendulum.of(p)}
        if section == "apex":
            model, src = m.SLIPPER(p), f"SLIPPER({p!r})"
            units = [u.l0, u.speed, 1.0, u.rate]
        else:
            speed = None
            if section == "held":
                speed = _f(w_l0 * S.logu(rng, 1e-3, 10.0) if rng.random() < 0.6
                           else u.speed * S.logu(rng, 0.3, 10.0))
            # the source's hip section (the default) or the COM's, half the blocks each
            velocity = "hip" if rng.random() < 0.5 else "com"
            model = m.SLIPPERTouchdown(p, speed=speed, velocity=velocity)
            src = f"SLIPPERTouchdown({p!r}, speed={speed!r}, velocity={velocity!r})"
            units = ([u.speed] if speed is None else []) + [1.0, 1.0, u.rate]
        return Built(model, src, np.array(units), M * p.g, M * p.g * p.l0, u, bins, extra)
    return build


def _slipper_actions(rng: Rng, b: Built, n: int) -> np.ndarray:
    beta = S.touchdown_angles()(rng, n)
    if not b.model.params.pitch_rate_action:
        return beta[:, None]
    return np.column_stack([beta, S.spin_rate(b.u.rate)(rng, n)])


def _slipper_apex_sample(rng: Rng, b: Built, n: int) -> Sample:
    u = b.u
    pd = b.extra["pd"]
    a = _slipper_actions(rng, b, n)
    ground = S.ground_steps(u.l0)(rng, n)
    phi = S.pendulum_angle()(rng, n)
    hip_clear = S.clearance(u.l0)(rng, n)
    y = ground + u.l0 * np.sin(a[:, 0]) + hip_clear - pd.rho_f * np.cos(phi)
    # some apexes with the body grazing the ground instead of the hip
    graze = rng.random(n) < 0.08
    y[graze] = (ground[graze] + pd.rho_b * np.cos(phi[graze])
                + S.clearance(1e-3 * u.l0)(rng, int(graze.sum())))
    vx = S.forward_speed(u.speed, b.extra["omega_l0"])(rng, n)
    phd = S.spin_rate(u.rate)(rng, n)
    return np.column_stack([y, vx, phi, phd]), a, ground


def _slipper_td_sample(rng: Rng, b: Built, n: int) -> Sample:
    u = b.u
    a = _slipper_actions(rng, b, n)
    cols = [S.velocity_angle()(rng, n), S.pendulum_angle()(rng, n), S.spin_rate(u.rate)(rng, n)]
    if b.model.speed is None:  # a speed is a magnitude: a negative one is bad input
        cols.insert(0, np.abs(S.forward_speed(u.speed, b.extra["omega_l0"])(rng, n)))
    ground = S.ground_steps(u.l0, p_flat=0.85)(rng, n)
    return np.column_stack(cols), a, ground


def _slipper_apex_energy(b: Built, x: np.ndarray, a: np.ndarray) -> float:
    p = b.model.params
    M = p.m_f + p.m_b
    i_c = p.I + p.m_f * p.m_b / M * p.r_c ** 2
    return 0.5 * M * x[1] ** 2 + M * p.g * x[0] + 0.5 * i_c * x[3] ** 2


def _slipper_td_energy(b: Built, x: np.ndarray, a: np.ndarray) -> float:
    """Full touchdown section (speed, delta, phi, phi_dot) of the hip's or the COM's
    velocity: the COM is at l0 sin(beta) - rho_f cos(phi) above the ground."""
    p = b.model.params
    x = b.extra["pd"].com_touchdown(x, b.model.velocity)
    M = p.m_f + p.m_b
    i_c = p.I + p.m_f * p.m_b / M * p.r_c ** 2
    return (0.5 * M * x[0] ** 2 + 0.5 * i_c * x[3] ** 2
            + p.g * (M * p.l0 * math.sin(float(a[0])) - p.m_b * p.r_c * math.cos(x[2])))


def _passive(b: Built, a: np.ndarray) -> bool:
    return b.model.params.hip_mode == "none"


TOUCHDOWN_MATCH = 1e-6  #: reported touchdown vs the first crossing, natural units [-]


def _touchdown_mismatch(b: Built, x, beta: float, t_td: float, td) -> str | None:
    """The model's reported touchdown state (l, theta, phi, l_dot, theta_dot, phi_dot),
    if it reports one, against the closed-form first crossing at ``t_td``: phi and
    l_dot must match (a later crossing has another phase and vertical speed)."""
    if td is None or not math.isfinite(t_td):
        return None
    td = np.asarray(td, float)
    if td.shape != (6,) or not np.all(np.isfinite(td)):
        return None
    pd = b.extra["pd"]
    y_c, vx, ph, phd = (float(v) for v in x)
    ph_td = ph + phd * t_td
    vxf = vx + pd.rho_f * phd * math.cos(ph_td)
    vyf = -pd.g * t_td - pd.rho_f * phd * math.sin(ph_td)
    ld = -vxf * math.cos(beta) + vyf * math.sin(beta)
    turns = max(1.0, abs(phd * t_td))
    d_phi = abs(math.remainder(float(td[2]) - ph_td, 2 * math.pi))
    v_scale = abs(vxf) + abs(vyf) + math.sqrt(pd.g * pd.l0)
    d_ld = abs(float(td[3]) - ld) / v_scale
    if d_phi <= TOUCHDOWN_MATCH * turns and d_ld <= TOUCHDOWN_MATCH * turns:
        return None
    return (f"touchdown at phi {float(td[2])!r}, l_dot {float(td[3])!r}; the first crossing "
            f"of the touchdown height is {t_td!r} s after the apex, at phi "
            f"{math.remainder(ph_td, 2 * math.pi)!r}, l_dot {ld!r}: a touchdown was missed")


def _slipper_apex_oracle(b, x, a, ground, row):
    pd = b.extra["pd"]
    v = oracle.slipper_apex_flight(pd, x, float(a[0]), ground)
    status, msg = _oracle_tokens(v.tokens, row, "first flight")
    if status == "ok" and "stance" in (v.tokens or ()) and math.isfinite(row["t_stance"]):
        bad = _touchdown_mismatch(b, x, float(a[0]), v.t_touchdown,
                                  row["info"].get("touchdown_state"))
        if bad:
            return "anomaly", bad
    if status != "ok" or row["failure"] is not None or not math.isfinite(v.t_touchdown):
        return status, msg
    bad = oracle.slipper_rise_check(pd, row["state"], row["t_flight"] - v.t_touchdown, 0.0)
    return ("anomaly", bad) if bad else ("ok", "")


def _slipper_td_oracle(b, x, a, ground, row):
    pd = b.extra["pd"]
    p = b.model.params
    held = b.model.speed is not None
    full = np.concatenate([[b.model.speed], x]) if held else x
    want = oracle.slipper_touchdown_start(pd, p.r_c, pd.com_touchdown(full, b.model.velocity),
                                          float(a[0]))
    status, msg = _oracle_tokens(want, row, "touchdown instant")
    if status != "ok" or row["failure"] is not None:
        return status, msg
    if held:
        speed = row["info"].get("speed")
        if speed is None:
            return "skip", ""
        new = np.concatenate([[speed], row["state"]])
    else:
        new = row["state"]
    bad = oracle.slipper_fall_check(pd, pd.com_touchdown(new, b.model.velocity), float(a[0]),
                                    row["t_flight"], ground)
    return ("anomaly", bad) if bad else ("ok", "")


def _slipper_bins(b: Built, x: np.ndarray, a: np.ndarray) -> dict[str, list[str]]:
    rate = np.abs(x[:, -1]) / b.u.rate
    spin = np.where(rate < 10, "<10", np.where(rate < 100, "10..100",
                                                np.where(rate < 1e3, "100..1e3", ">=1e3")))
    return {"|phi_dot|/sqrt(g/l0)": spin.tolist(),
            **{k: [v] * len(x) for k, v in b.bins.items()}}


def _slipper_td_bad_ctor(b: Built) -> list[tuple[str, str]]:
    p = repr(b.model.params)
    return [(f"speed={v}", f"SLIPPERTouchdown({p}, speed={v}, velocity={b.model.velocity!r})")
            for v in ("float('nan')", "-1.0", "0.0", "True", "'1.0'", "float('inf')")]


# ======================================================================================
# Spoked runners (docs/models.md, "Spoked runner"): picked up when slip_envs.models has them.
# Their parameters are set by field name on the class's defaults (m, k, l0, g, r_g, d),
# their states drawn by coordinate name.
# ======================================================================================
def _spoked_build(cls_name: str) -> Callable[[Rng], Built]:
    def build(rng: Rng) -> Built:
        m = _models()
        cls = getattr(m, cls_name)
        default = cls().params
        u = S.random_units(rng)
        mass = _f(S.logu(rng, 1e-2, 1e3))
        k_rel = _f(S.logu(rng, 2.0, 1e3))
        values = {"m": mass, "k": k_rel * mass * u.g / u.l0, "l0": u.l0, "g": u.g,
                  "r_g": 0.0 if rng.random() < 0.1 else _f(u.l0 * S.logu(rng, 1e-3, 1.0)),
                  "d": int(rng.integers(2, 13))}
        names = {f.name for f in dataclasses.fields(default)}
        p = dataclasses.replace(default, **{k: v for k, v in values.items() if k in names})
        model = cls(p)
        unit = {"y": u.l0, "vx": u.speed, "omega": u.rate, "theta": 1.0, "l_dot": u.speed,
                "theta_dot": u.rate}
        units = np.array([unit.get(n, 1.0) for n in model.state_names])
        return Built(model, f"{cls_name}({p!r})", units, mass * u.g, mass * u.g * u.l0, u,
                     {"k l0/(m g)": _decade(k_rel)},
                     {"omega_l0": math.sqrt(values["k"] / mass) * u.l0})
    return build


def _positive_speed(unit: float) -> S.Draw:
    """Speeds > 0 [unit = sqrt(g l0)]: ordinary, slow, subnormal-small, fast, absurd."""
    return lambda rng, k: unit * S.mixture(rng, k, [
        (0.55, S.log_range(1e-2, 3.0)),
        (0.15, S.log_range(1e-6, 1e-2)),
        (0.05, S.log_range(1e-300, 1e-6)),
        (0.15, S.log_range(3.0, 1e3)),
        (0.10, S.log_range(1e3, 1e200)),
    ])


def _kappas() -> S.Draw:
    """Stiffness scales inside the model's KAPPA_RANGE (its edges included): a kappa
    outside it is invalid input, checked by the bad-input phase (``_spoked_bad``)."""
    from slip_envs.models.spoked import KAPPA_RANGE
    lo, hi = KAPPA_RANGE
    return lambda rng, k: S.mixture(rng, k, [
        (0.5, S.log_range(max(lo, 0.3), min(hi, 3.0))), (0.1, S.const(1.0)),
        (0.3, S.log_range(lo, hi)), (0.1, S.choice([lo, hi]))])


def _spoked_sample(rng: Rng, b: Built, n: int) -> Sample:
    """Valid inputs only (valid input must never raise): theta in (0, pi) and
    l_dot > 0 at the spoked runner's liftoff section, kappa in KAPPA_RANGE; both
    models take a next-ground height."""
    u = b.u
    draws = {"y": None, "vx": S.forward_speed(u.speed, b.extra["omega_l0"]),
             "omega": S.spin_rate(u.rate), "theta": S.touchdown_angles(),
             "l_dot": _positive_speed(u.speed), "theta_dot": S.spin_rate(u.rate)}
    names = b.model.state_names
    cols = {}
    for name in names:
        if name not in draws:
            raise ValueError(f"the fuzz table has no draw for state coordinate {name!r}")
        if draws[name] is not None:
            cols[name] = draws[name](rng, n)
    action_names = b.model.action_names
    if action_names == ("beta",):
        a = S.touchdown_angles()(rng, n)
    else:  # a stiffness scale kappa
        a = _kappas()(rng, n)
    ground = S.ground_steps(u.l0)(rng, n)
    if "y" in names:
        cols["y"] = ground + u.l0 * np.sin(a) + S.clearance(u.l0)(rng, n)
    return np.column_stack([cols[nm] for nm in names]), a[:, None], ground


def _spoked_bad(b: Built) -> list[tuple[str, str]]:
    """Out-of-range liftoff states and stiffness scales of the spoked runner (ValueError)."""
    from slip_envs.models.spoked import KAPPA_RANGE
    src = b.src
    lo, hi = KAPPA_RANGE
    good = "[1.2, 1.0, 1.0]"
    calls = [(f"state {x}", f"{src}.stride({x}, [1.0])")
             for x in ("[1.2, 0.0, 1.0]", "[1.2, -1.0, 1.0]", "[0.0, 1.0, 1.0]",
                       "[3.141592653589793, 1.0, 1.0]", "[-0.5, 1.0, 1.0]", "[4.0, 1.0, 1.0]")]
    calls += [(f"kappa = {k!r}", f"{src}.stride({good}, [{k!r}])")
              for k in (0.0, -1.0, math.nextafter(lo, 0.0), math.nextafter(hi, math.inf), 1e3)]
    return calls


def _spoked_energy(b: Built, x: np.ndarray, a: np.ndarray) -> float:
    p = b.model.params
    q = dict(zip(b.model.state_names, x))
    i = p.m * getattr(p, "r_g", 0.0) ** 2
    if "y" in q:  # flywheel SLIP at the apex
        return 0.5 * p.m * q["vx"] ** 2 + p.m * p.g * q["y"] + 0.5 * i * q["omega"] ** 2
    return (0.5 * p.m * (q["l_dot"] ** 2 + (p.l0 * q["theta_dot"]) ** 2)
            + p.m * p.g * p.l0 * math.sin(q["theta"]) + 0.5 * i * q["theta_dot"] ** 2)


# ======================================================================================
def _slipper_cases() -> list[Case]:
    out = []
    modes = [("none", False), ("constant", False), ("p", False), ("p", True)]
    for section in ("apex", "held", "free"):
        for hip, rate in modes:
            label = hip + ("+rate" if rate else "")
            apex = section == "apex"
            conservative = (apex or section == "free")
            out.append(Case(
                name=f"SLIPPER/{section}/{label}" if apex else
                f"SLIPPERTouchdown/{section}/{label}",
                build=_slipper_build(hip, rate, section),
                sample=_slipper_apex_sample if apex else _slipper_td_sample,
                angles=(2,) if apex else ((0, 1) if section == "held" else (1, 2)),
                energy=(_slipper_apex_energy if apex else _slipper_td_energy)
                if conservative else None,
                conserves=_passive if conservative else None,
                reference=references.slipper_apex if apex else references.slipper_touchdown,
                oracle=_slipper_apex_oracle if apex else _slipper_td_oracle,
                requires=("SLIPPER", "SLIPPERTouchdown"), starts_in_stance=not apex,
                slow_reference=True,
                keep_info=("touchdown_state",) if apex else ("speed",),
                bad_ctor=None if apex else _slipper_td_bad_ctor,
                bins=_slipper_bins))
    return out


CASES: list[Case] = [
    Case("SLIP", _slip_build, _slip_sample, energy=_slip_energy,
         conserves=lambda b, a: True, reference=references.slip_apex, oracle=_slip_oracle,
         cheap_oracle=True, requires=("SLIP",)),
    Case("SLIPTouchdown", _slip_td_build, _slip_td_sample, angles=(0,),
         reference=references.slip_touchdown, oracle=_slip_td_oracle, cheap_oracle=True,
         requires=("SLIPTouchdown",), starts_in_stance=True, bad_ctor=_slip_td_bad_ctor),
    *[Case(f"Hopper/{v}/{c}", _hopper_build(v, c), _hopper_sample(v == "spring"),
           energy=_hopper_energy if v == "impulse" else None,
           conserves=_hopper_conserves if v == "impulse" else None,
           reference=references.hopper_impulse if v == "impulse" else references.hopper_spring,
           requires=("Hopper",))
      for v in ("impulse", "spring") for c in ("discrete", "continuous")],
    *_slipper_cases(),
    Case("FlywheelSLIP", _spoked_build("FlywheelSLIP"), _spoked_sample, energy=_spoked_energy,
         dissipative=True, reference=references_spoked.flywheel_apex,
         requires=("FlywheelSLIP",)),
    Case("SpokedRunner", _spoked_build("SpokedRunner"), _spoked_sample, angles=(0,),
         energy=_spoked_energy, dissipative=True, reference=references_spoked.spoked_liftoff,
         requires=("SpokedRunner",), bad_ctor=_spoked_bad),
]
CASES_BY_NAME = {c.name: c for c in CASES}
