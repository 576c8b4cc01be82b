"""Derive the SLIPPER stance equations of motion with sympy and generate compiled code.

SLIPPER (notes §3.2; docs/models.md, "SLIPPER"): a massless spring leg, a frame (hip) point
mass ``m_f`` at the top of the leg and a body point mass ``m_b`` hanging from the hip
on a rigid link of length ``r_c``, plus an optional extra rotational inertia ``I`` that
turns with the link. Generalized coordinates in stance, relative to the pinned foot:

* ``l``     leg length [m];
* ``theta`` leg angle from the ground [rad], hip at x_f = -l cos(theta), y_f = l sin(theta);
* ``phi``   pendulum angle [rad], body at x_b = x_f - r_c sin(phi), y_b = y_f - r_c cos(phi)
  (the source code's offset: phi = 0 hangs the body straight below the hip; the notes
  write another offset, docs/models.md takes the code's).

Lagrangian (docs/models.md, "Stance: Lagrangian and its derivation"):

    L = 1/2 m_f |v_f|^2 + 1/2 m_b |v_b|^2 + 1/2 I phi_dot^2
        - 1/2 k (l - l0)^2 - m_f g y_f - m_b g y_b,

with the hip torque ``tau`` between leg and body as generalized forces
``Q = (0, -tau, +tau)`` on ``(l, theta, phi)``. Euler-Lagrange gives ``M(q) q_ddot = f(q,
q_dot, tau)``. Nothing of the notes' expanded equations (which contain typos) is used.

Run ``python tools/derive_slipper.py`` to (re)write ``slip_envs/models/_slipper_eom.py``.
The output is deterministic: ``tests/test_slipper_eom_generated.py`` regenerates the text
and compares it with the file, and builds its scipy reference from :func:`derive`.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

#: Where the generated module goes, relative to the repository root.
OUTPUT = Path(__file__).resolve().parents[1] / "slip_envs" / "models" / "_slipper_eom.py"

#: Argument order of every generated function (state, torque, parameters).
STATE_NAMES = ("l", "theta", "phi", "l_dot", "theta_dot", "phi_dot")
PARAM_NAMES = ("m_f", "m_b", "r_c", "I", "k", "l0", "g")


@dataclass(frozen=True)
class SlipperEOM:
    """The sympy objects of the derivation.

    Attributes:
        q, qd: generalized coordinates (l, theta, phi) and their rates.
        tau: hip torque symbol [N m].
        params: (m_f, m_b, r_c, I, k, l0, g) symbols.
        lagrangian: L(q, qd).
        mass_matrix: M(q), 3x3, symmetric.
        forcing: f(q, qd, tau), 3x1, so that M q_ddot = f.
        energy: total mechanical energy T + V.
        positions: dict name -> sympy expression of x_f, y_f, x_b, y_b (foot frame).
    """

    q: tuple[sp.Symbol, ...]
    qd: tuple[sp.Symbol, ...]
    tau: sp.Symbol
    params: tuple[sp.Symbol, ...]
    lagrangian: sp.Expr
    mass_matrix: sp.Matrix
    forcing: sp.Matrix
    energy: sp.Expr
    positions: dict


def derive() -> SlipperEOM:
    """Euler-Lagrange equations of SLIPPER in stance, from the Lagrangian above."""
    t = sp.Symbol("t")
    m_f, m_b, r_c, I, k, l0, g = sp.symbols("m_f m_b r_c I k l0 g", positive=True)
    tau = sp.Symbol("tau", real=True)
    lf, thf, phf = (sp.Function(n)(t) for n in ("l", "theta", "phi"))

    x_f = -lf * sp.cos(thf)
    y_f = lf * sp.sin(thf)
    x_b = x_f - r_c * sp.sin(phf)
    y_b = y_f - r_c * sp.cos(phf)

    def speed2(x: sp.Expr, y: sp.Expr) -> sp.Expr:
        return sp.diff(x, t) ** 2 + sp.diff(y, t) ** 2

    kinetic = (sp.Rational(1, 2) * m_f * speed2(x_f, y_f)
               + sp.Rational(1, 2) * m_b * speed2(x_b, y_b)
               + sp.Rational(1, 2) * I * sp.diff(phf, t) ** 2)
    potential = sp.Rational(1, 2) * k * (lf - l0) ** 2 + m_f * g * y_f + m_b * g * y_b
    lagr_t = kinetic - potential

    coords_t = (lf, thf, phf)
    generalized_forces = (sp.Integer(0), -tau, tau)  # +tau on phi, -tau on theta
    eqs = []
    for qi, Qi in zip(coords_t, generalized_forces):
        eqs.append(sp.diff(sp.diff(lagr_t, sp.diff(qi, t)), t) - sp.diff(lagr_t, qi) - Qi)

    # Replace the functions of time by plain symbols.
    l, theta, phi = sp.symbols("l theta phi", real=True)
    l_dot, theta_dot, phi_dot = sp.symbols("l_dot theta_dot phi_dot", real=True)
    l_dd, theta_dd, phi_dd = sp.symbols("l_dd theta_dd phi_dd", real=True)
    subs = {}
    for f_t, q, qd, qdd in zip(coords_t, (l, theta, phi), (l_dot, theta_dot, phi_dot),
                               (l_dd, theta_dd, phi_dd)):
        subs[sp.diff(f_t, t, 2)] = qdd
        subs[sp.diff(f_t, t)] = qd
        subs[f_t] = q

    def plain(expr: sp.Expr) -> sp.Expr:
        # Highest derivatives first so that xreplace does not clobber them.
        for key in sorted(subs, key=lambda e: -sp.count_ops(e)):
            expr = expr.subs(key, subs[key])
        return expr

    eqs_plain = [sp.expand(plain(e)) for e in eqs]
    acc = (l_dd, theta_dd, phi_dd)
    mass = sp.zeros(3, 3)
    forcing = sp.zeros(3, 1)
    for i, e in enumerate(eqs_plain):
        for j, a in enumerate(acc):
            mass[i, j] = sp.simplify(e.coeff(a))
        rest = e - sum(mass[i, j] * acc[j] for j in range(3))
        forcing[i, 0] = sp.simplify(-sp.expand(rest))

    energy = sp.simplify(plain(kinetic + potential))
    positions = {name: plain(expr) for name, expr in
                 (("x_f", x_f), ("y_f", y_f), ("x_b", x_b), ("y_b", y_b))}
    return SlipperEOM(q=(l, theta, phi), qd=(l_dot, theta_dot, phi_dot), tau=tau,
                      params=(m_f, m_b, r_c, I, k, l0, g), lagrangian=plain(lagr_t),
                      mass_matrix=mass, forcing=forcing, energy=energy, positions=positions)


# ------------------------------------------------------------------------------------
# Code generation
# ------------------------------------------------------------------------------------
_HEADER = '''\
# GENERATED by tools/derive_slipper.py from the SLIPPER Lagrangian (docs/models.md, "Stance: Lagrangian and its derivation").
# DO NOT EDIT: change the derivation and run `python tools/derive_slipper.py`.
# tests/test_slipper_eom_generated.py regenerates this text and compares.
"""SLIPPER stance equations of motion, M(q) q_ddot = f(q, q_dot, tau) (notes §3.2).

Coordinates relative to the pinned foot: leg length ``l`` [m], leg angle from the ground
``theta`` [rad] (hip at (-l cos theta, l sin theta)), pendulum angle ``phi`` [rad] (body at
hip - r_c (sin phi, cos phi)). ``tau`` [N m] is the hip torque, +tau on phi, -tau on theta.
Parameters: m_f, m_b [kg], r_c [m], I [kg m^2], k [N/m], l0 [m], g [m/s^2].

``stance_accel`` returns (l_dd, theta_dd, phi_dd) by Cramer's rule on the symmetric 3x3
mass matrix (``stance_accel_sc`` does the same from sin/cos of the angles);
``stance_energy`` is the total mechanical energy T + V [J] with the foot at height 0.
``stance_field`` is the first-order vector field on (l, theta, phi, cos theta, sin theta,
cos phi, sin phi, l_dot, theta_dot, phi_dot) and ``stance_step`` one step of the
Gragg-Bulirsch-Stoer extrapolation scheme of ``_integrators`` (modified midpoint rule,
Aitken-Neville in h^2; Hairer, Norsett & Wanner, Solving ODEs I, II.9) on that field,
unrolled over the components, returning the tableau's error estimate.
"""
from __future__ import annotations

from math import cos, sin

from numba import njit

from slip_envs.models._integrators import NEVILLE, STEP_SEQUENCE
'''


#: sin/cos of phi - theta from those of theta and phi (no transcendental calls).
_DIFF_PREAMBLE = [
    "s_d = s_ph * c_th - c_ph * s_th  # sin(phi - theta)",
    "c_d = c_ph * c_th + s_ph * s_th  # cos(phi - theta)",
]
#: ... and sin/cos of theta and phi themselves, for the functions of the angles.
_TRIG_PREAMBLE = [
    "s_th = sin(theta)",
    "c_th = cos(theta)",
    "s_ph = sin(phi)",
    "c_ph = cos(phi)",
] + _DIFF_PREAMBLE


def _trig_symbols(eom: SlipperEOM, exprs: list[sp.Expr]) -> list[sp.Expr]:
    """Replace sin/cos of theta, phi and phi - theta by the preamble's symbols."""
    l, theta, phi = eom.q
    s_th, c_th, s_ph, c_ph, s_d, c_d = sp.symbols("s_th c_th s_ph c_ph s_d c_d", real=True)
    table = {sp.sin(phi - theta): s_d, sp.sin(theta - phi): -s_d,
             sp.cos(phi - theta): c_d, sp.cos(theta - phi): c_d,
             sp.sin(theta): s_th, sp.cos(theta): c_th, sp.sin(phi): s_ph, sp.cos(phi): c_ph}
    out = [sp.sympify(e).xreplace(table) for e in exprs]
    for e in out:
        left = [a for a in e.atoms(sp.sin, sp.cos)]
        if left:
            raise RuntimeError(f"untranslated trigonometric terms {left} in {e}")
    return out


def _emit_function(name: str, args: tuple[str, ...], exprs: list[sp.Expr],
                   out_names: list[str], doc: str, tail: list[str], returns: str,
                   preamble: list[str], decorator: str = "@njit(cache=True)") -> str:
    """Generate one numba function: preamble, cse'd assignments, ``tail``, return."""
    symbols = sp.numbered_symbols("x")
    replacements, reduced = sp.cse(exprs, symbols=symbols, optimizations="basic",
                                   order="canonical")
    lines = ["", "", decorator, f"def {name}({', '.join(args)}):  # pragma: no cover",
             f'    """{doc}"""']
    lines.extend(f"    {line}" for line in preamble)
    for sym, expr in replacements:
        lines.append(f"    {sym} = {sp.pycode(expr, fully_qualified_modules=False)}")
    for out, expr in zip(out_names, reduced):
        lines.append(f"    {out} = {sp.pycode(expr, fully_qualified_modules=False)}")
    lines.extend(f"    {line}" for line in tail)
    lines.append(f"    return {returns}")
    return "\n".join(lines) + "\n"


#: The field and the accelerations are inlined into their callers at numba's IR level:
#: the GBS step evaluates the field dozens of times, and calls cost a quarter of its time.
_INLINE = '@njit(cache=True, inline="always")'

#: Names of the integrator state: the angles' cosines and sines ride along, so that a
#: field evaluation needs no transcendental call.
FIELD_STATE = ("l", "theta", "phi", "c_th", "s_th", "c_ph", "s_ph", "l_dot", "theta_dot",
               "phi_dot")


def _emit_field() -> str:
    """The stance vector field on FIELD_STATE, hip torque tau = c0 - kp * phi_dot."""
    z = [f"z{i}" for i in range(len(FIELD_STATE))]
    return "\n".join([
        "", "", _INLINE,
        f"def stance_field({', '.join(z)}, c0, kp, m_f, m_b, r_c, I, k, l0, g):"
        "  # pragma: no cover",
        '    """d/dt of (l, theta, phi, cos theta, sin theta, cos phi, sin phi, l_dot,',
        '    theta_dot, phi_dot) in stance, with the hip torque tau = c0 - kp * phi_dot."""',
        "    a0, a1, a2 = stance_accel_sc(z0, z4, z3, z6, z5, z7, z8, z9, c0 - kp * z9, m_f,"
        " m_b, r_c, I, k, l0, g)",
        "    return z7, z8, z9, -z4 * z8, z3 * z8, -z6 * z9, z5 * z9, a0, a1, a2",
    ]) + "\n"


def _emit_step() -> str:
    """One Gragg-Bulirsch-Stoer step on the stance field, with its error estimate.

    The scheme of ``slip_envs/models/_integrators.py`` (Hairer, Norsett & Wanner, Solving
    ODEs I, II.9): for each member n_j = STEP_SEQUENCE[j] of the step sequence, the
    modified midpoint rule with n_j substeps of h / n_j (the first substep, an Euler step,
    uses the given f(y), shared by all members; no smoothing step), then Aitken-Neville
    extrapolation in h^2 with the coefficients NEVILLE[j, k]. The step returns the last
    diagonal entry T[N-1, N-1] (order 2 N) and the scaled error estimate
    max_i |T[N-1, N-1]_i - T[N-1, N-2]_i| * inv_scale[i], the difference of the two
    highest-order entries of the tableau's last row (the estimate of ODEX, Hairer et al.
    II.9; it bounds the error of the order-(2 N - 2) entry, so it overestimates that of
    the returned one). The stages and the extrapolation table are unrolled over the
    state's components into scalars (no array allocation); the substeps are a loop. The
    template uses nothing of the field but its name and size. The generated code names
    STEP_SEQUENCE and NEVILLE, imported from ``_integrators``: it contains no coefficients
    of its own.
    """
    from slip_envs.models._integrators import N_STAGES, STEP_SEQUENCE

    ny = len(FIELD_STATE)
    comps = range(ny)
    args = "c0, kp, m_f, m_b, r_c, I, k, l0, g"
    evals = sum(int(n) - 1 for n in STEP_SEQUENCE) + 1  # f(y) is given; + f(out)
    lines = ["", "", "@njit(cache=True)",
             f"def stance_step(y, f, h, out, f_out, inv_scale, {args}):  # pragma: no cover",
             '    """One Gragg-Bulirsch-Stoer step of length h (order 2 N_STAGES).',
             "",
             "    Modified midpoint rule with n_j = STEP_SEQUENCE[j] substeps for each member",
             "    of the step sequence, Aitken-Neville extrapolation in h^2 (NEVILLE, see",
             "    _integrators; Hairer, Norsett & Wanner, Solving ODEs I, II.9).",
             "    y, out: integrator states (see stance_field); f = f(y) on entry, shared by",
             "    all members; on exit f_out = f(out), which is the next step's f.",
             "    Returns the error estimate max_i |T[N-1, N-1]_i - T[N-1, N-2]_i| *",
             "    inv_scale[i] (the two highest-order entries of the tableau's last row).",
             f"    {evals} field evaluations (N_STAGES = {N_STAGES}).",
             '    """']
    lines += [f"    y{i} = y[{i}]" for i in comps]
    lines += [f"    f{i} = f[{i}]" for i in comps]
    prev = ", ".join(f"u{i}" for i in comps)
    cur = ", ".join(f"v{i}" for i in comps)
    for j in range(N_STAGES):
        lines.append(f"    # member {j}: STEP_SEQUENCE[{j}] midpoint substeps")
        lines.append(f"    hs = h / STEP_SEQUENCE[{j}]")
        lines.append("    h2 = 2.0 * hs")
        lines.append(f"    {prev} = {', '.join(f'y{i}' for i in comps)}")
        lines += [f"    v{i} = y{i} + hs * f{i}" for i in comps]
        lines.append(f"    for _ in range(STEP_SEQUENCE[{j}] - 1):")
        lines.append(f"        {', '.join(f'd{i}' for i in comps)} = stance_field({cur}, {args})")
        lines += [f"        u{i}, v{i} = v{i}, u{i} + h2 * d{i}" for i in comps]
        lines += [f"    t{j}_0_{i} = v{i}" for i in comps]
        for kk in range(1, j + 1):
            lines.append(f"    c = NEVILLE[{j}, {kk}]")
            lines += [f"    t{j}_{kk}_{i} = t{j}_{kk - 1}_{i} + (t{j}_{kk - 1}_{i} - "
                      f"t{j - 1}_{kk - 1}_{i}) * c" for i in comps]
    last = N_STAGES - 1
    lines += [f"    out[{i}] = t{last}_{last}_{i}" for i in comps]
    lines.append("    err = 0.0")
    for i in comps:
        lines.append(f"    e = abs(t{last}_{last}_{i} - t{last}_{last - 1}_{i}) * inv_scale[{i}]")
        lines.append("    if e > err or e != e:")
        lines.append("        err = e")
    outs = ", ".join(f"t{last}_{last}_{i}" for i in comps)
    lines.append(f"    fo = stance_field({outs}, {args})")
    lines += [f"    f_out[{i}] = fo[{i}]" for i in comps]
    lines.append("    return err")
    return "\n".join(lines) + "\n"


def render(eom: SlipperEOM | None = None) -> str:
    """The text of ``_slipper_eom.py`` (deterministic for a given sympy version)."""
    eom = derive() if eom is None else eom
    args = STATE_NAMES + ("tau",) + PARAM_NAMES
    m = eom.mass_matrix
    upper = [m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2]]
    names_m = ["M00", "M01", "M02", "M11", "M12", "M22"]
    if m[0, 1] != 0:
        raise RuntimeError("expected M01 = 0 (l and theta are orthogonal coordinates)")
    exprs = _trig_symbols(eom, [e for e, n in zip(upper, names_m) if n != "M01"]
                          + [eom.forcing[i, 0] for i in range(3)])
    names = [n for n in names_m if n != "M01"] + ["f0", "f1", "f2"]
    cramer = [
        "# Cramer's rule for the symmetric 3x3 system M a = f, with M01 = 0",
        "C00 = M11 * M22 - M12 * M12",
        "C01 = M02 * M12",
        "C02 = -M02 * M11",
        "C11 = M00 * M22 - M02 * M02",
        "C12 = -M00 * M12",
        "C22 = M00 * M11",
        "inv_det = 1.0 / (M00 * C00 + M02 * C02)",
        "l_dd = (C00 * f0 + C01 * f1 + C02 * f2) * inv_det",
        "theta_dd = (C01 * f0 + C11 * f1 + C12 * f2) * inv_det",
        "phi_dd = (C02 * f0 + C12 * f1 + C22 * f2) * inv_det",
    ]
    sc_args = ("l", "s_th", "c_th", "s_ph", "c_ph", "l_dot", "theta_dot", "phi_dot",
               "tau") + PARAM_NAMES
    text = _HEADER
    text += _emit_function(
        "stance_accel_sc", sc_args, exprs, names,
        "Stance accelerations from l, sin/cos of theta and phi, and the rates.\n\n"
        "    The integrator carries (cos, sin) of both angles as state, so that an evaluation\n"
        "    needs no transcendental function. Returns (l_dd [m/s^2], theta_dd, phi_dd\n"
        "    [rad/s^2]).\n    ",
        cramer, "l_dd, theta_dd, phi_dd", _DIFF_PREAMBLE, decorator=_INLINE)
    wrapper = (
        "\n\n@njit(cache=True)\n"
        f"def stance_accel({', '.join(args)}):  # pragma: no cover\n"
        '    """Accelerations (l_dd [m/s^2], theta_dd, phi_dd [rad/s^2]) in stance."""\n'
        "    return stance_accel_sc(l, sin(theta), cos(theta), sin(phi), cos(phi), l_dot,\n"
        "                           theta_dot, phi_dot, tau, m_f, m_b, r_c, I, k, l0, g)\n")
    text += wrapper
    text += _emit_field()
    text += _emit_step()
    e_args = STATE_NAMES + PARAM_NAMES
    text += _emit_function("stance_energy", e_args, _trig_symbols(eom, [eom.energy]),
                           ["energy"],
                           "Total mechanical energy T + V [J] in stance, foot at height 0.",
                           [], "energy", _TRIG_PREAMBLE)
    return text


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the generated module."""
    argv = sys.argv[1:] if argv is None else argv
    text = render()
    if "--check" in argv:
        same = OUTPUT.exists() and OUTPUT.read_text() == text
        print(f"{OUTPUT}: {'up to date' if same else 'OUT OF DATE'}")
        return 0 if same else 1
    OUTPUT.write_text(text)
    print(f"wrote {OUTPUT}")
    # numba keys a cached kernel on its own file only: the SLIPPER stride kernels in
    # _slipper_kernel.py would keep the old compiled equations. Drop the stale entries.
    cache = OUTPUT.parent / "__pycache__"
    stale = ([q for pat in ("slipper.*.nb[ic]", "_slipper_kernel.*.nb[ic]",
                            "_slipper_eom.*.nb[ic]") for q in cache.glob(pat)]
             if cache.is_dir() else [])
    for path in stale:
        path.unlink()
    if stale:
        print(f"removed {len(stale)} stale numba cache files from {cache}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
