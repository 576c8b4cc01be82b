"""Command line: ``python -m slip_envs.analysis {fixed-points, stability-map, robustness, ...}``.

Each subcommand writes JSON and PNG files to ``--out`` and prints a short table.
Subcommands from ``slip_envs.analysis.hopper_maps`` and ``slip_envs.analysis.slipper_study`` are added when
those modules exist (each offers ``register_cli(subparsers)``).

Examples::

    python -m slip_envs.analysis fixed-points --beta 68
    python -m slip_envs.analysis stability-map --n-k 40 --n-beta 40 --out runs/map
    python -m slip_envs.analysis stability-map --sweep touchdown --g-tilde 0.2 --k-range 5 40
    python -m slip_envs.analysis robustness --beta 68 --roughness 0.01 --seeds 20
    python -m slip_envs.analysis bifurcation --parameter beta --range 60 75
    python -m slip_envs.analysis bifurcation --section touchdown --parameter k_tilde --beta 72
    python -m slip_envs.analysis figures --out runs/figures --only seyfarth_region
    python -m slip_envs.analysis viability --n-states 200 --n-actions 200
    python -m slip_envs.analysis viability --model hopper --theta-max 45
    python -m slip_envs.analysis stability-map --engine dask --scheduler tcp://host:8786
"""
from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slip_envs.analysis._cli import (finite_float, int_arg, nonnegative_float, positive_float,
                                     positive_int, real_arg, touchdown_angle_deg, write_json)

EXTENSIONS = ("slip_envs.analysis.hopper_maps", "slip_envs.analysis.slipper_study",
              "slip_envs.analysis.spoked_study")  #: modules adding subcommands
DEFAULT_APEX = 1.0  #: default apex height defining the energy [m]
DEFAULT_SPEED = 5.0  #: default apex speed defining the energy [m/s]
COBWEB_OFFSET = 0.05  #: cobweb start, as a fraction of the way from x* to the range end
#: every subcommand shows its defaults in --help
HELP_FORMAT = argparse.ArgumentDefaultsHelpFormatter
#: bifurcation diagrams: parameter -> (unit shown, factor from the shown unit to SI, default range)
BIF_PARAMETERS = {
    "apex": {"beta": ("deg", math.pi / 180.0, (60.0, 75.0)), "k": ("N/m", 1.0, (10_000.0, 40_000.0)),
             "energy": ("J", 1.0, (1700.0, 1900.0))},
    "touchdown": {"beta": ("deg", math.pi / 180.0, (60.0, 80.0)), "k_tilde": ("-", 1.0, (1.0, 30.0)),
                  "g_tilde": ("-", 1.0, (0.2, 1.5))},
}
BIF_SCAN = 200  #: starts scanned for the gaits a bifurcation diagram starts from
#: viability grids by model: (state cells per coordinate, actions)
VIABILITY_GRID = {"slip": (200, 200), "hopper": (100, 41)}


# --- argument types ----------------------------------------------------------------------
_angle_deg = touchdown_angle_deg


def _check_range(parser: argparse.ArgumentParser, name: str, rng: Sequence[float]) -> None:
    if not rng[0] < rng[1]:
        parser.error(f"{name} must be LO HI with LO < HI, got {list(rng)}")


# --- shared options ---------------------------------------------------------------------------
def _add_slip_options(p: argparse.ArgumentParser, with_k: bool = True, note: str = "") -> None:
    g = p.add_argument_group("SLIP parameters (SI units)" + note)
    g.add_argument("--m", type=positive_float, default=80.0, help="mass [kg]")
    if with_k:
        g.add_argument("--k", type=positive_float, default=20_000.0,
                       help="leg stiffness [N/m]")
    g.add_argument("--l0", type=positive_float, default=1.0, help="leg rest length [m]")
    g.add_argument("--g", type=positive_float, default=9.81, help="gravity [m/s^2]")
    e = p.add_argument_group("energy level (apex section)" + note)
    e.add_argument("--apex-height", type=positive_float, default=DEFAULT_APEX,
                   help="apex height defining the energy E = m g y + m v^2/2 [m]")
    e.add_argument("--speed", type=positive_float, default=DEFAULT_SPEED,
                   help="apex speed defining the energy [m/s]")
    e.add_argument("--energy", type=positive_float, default=None,
                   help="total energy [J]; overrides --apex-height/--speed")


def _slip(args):
    from slip_envs.models.slip import SLIP, SLIPParams

    return SLIP(SLIPParams(m=args.m, k=args.k, l0=args.l0, g=args.g))


def _energy(args) -> float:
    if args.energy is not None:
        return args.energy
    return args.m * args.g * args.apex_height + 0.5 * args.m * args.speed**2


def _out_dir(path: str) -> Path:
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[str(h) for h in header]] + [[_fmt(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{v:.6g}"
    return str(v)


# --- fixed-points ---------------------------------------------------------------------------
def _cmd_fixed_points(args) -> int:
    from slip_envs.analysis import plots
    from slip_envs.analysis.fixed_points import find_fixed_points

    p = args._parser
    beta = math.radians(args.beta)
    out = _out_dir(args.out)
    if args.section == "apex":
        model = _slip(args)
        E = _energy(args)
        y_lo = args.l0 * math.sin(beta)
        y_hi = E / (args.m * args.g)
        if y_hi <= y_lo:
            p.error(f"energy {E:.6g} J is below the touchdown height m g l0 sin(beta): "
                    "no stride can start")
        lo, hi = args.y_range if args.y_range else (y_lo + 1e-6, y_hi - 1e-3)
        _check_range(p, "--y-range", (lo, hi))
        ys = np.linspace(lo, hi, args.n_starts)
        starts = np.column_stack([ys, np.full_like(ys, args.speed)])
        fps = find_fixed_points(model, starts, [beta], energy=E, tol=args.tol)
        coord, label = 0, "y [m]"
        xs = np.linspace(lo, hi, 200)

        def P(yv):
            try:
                x = model.state_from_energy(float(yv), E)
            except ValueError:
                return math.nan
            s = model.stride(x, [beta])
            return s.state[0] if s.failure is None else math.nan
    else:
        from slip_envs.models.slip import SLIPParams, SLIPTouchdown

        model = SLIPTouchdown(SLIPParams(m=args.m, k=args.k, l0=args.l0, g=args.g),
                              speed=args.speed)
        E = None
        lo, hi = args.delta_range
        _check_range(p, "--delta-range", (lo, hi))
        starts = np.linspace(lo, hi, args.n_starts).reshape(-1, 1)
        fps = find_fixed_points(model, starts, [beta], tol=args.tol)
        coord, label = 0, "delta [rad]"
        xs = np.linspace(lo, hi, 200)

        def P(d):
            s = model.stride([float(d)], [beta])
            return s.state[0] if s.failure is None else math.nan
    Px = np.array([P(v) for v in xs])
    stable_fp = [fp for fp in fps if fp.stable]
    start = None
    if stable_fp:
        # cobweb from a start displaced towards the upper end of the range
        start = stable_fp[0].state[coord] + COBWEB_OFFSET * (hi - stable_fp[0].state[coord])
    fig = plots.plot_return_map(xs, Px, cobweb_start=start, cobweb_map=P,
                                fixed_points=[fp.state[coord] for fp in fps],
                                stable=[fp.stable for fp in fps], xlabel=label,
                                ylabel=label.replace(" [", "' ["),
                                title=f"SLIP {args.section} map, beta = {args.beta:g} deg",
                                path=out / "return_map.png")
    plots.close(fig)
    mult = np.concatenate([fp.multipliers for fp in fps]) if fps else np.zeros(0, complex)
    triv = np.concatenate([fp.trivial for fp in fps]) if fps else np.zeros(0, bool)
    fig = plots.plot_multipliers(mult, triv, path=out / "multipliers.png",
                                 title=f"multipliers, beta = {args.beta:g} deg")
    plots.close(fig)
    report = {"section": args.section, "beta_deg": args.beta, "energy": E,
              "params": {"m": args.m, "k": args.k, "l0": args.l0, "g": args.g},
              "speed": args.speed, "fixed_points": [fp.to_dict() for fp in fps]}
    write_json(out / "fixed_points.json", report)
    names = model.state_names
    rows = []
    for fp in fps:
        lam = fp.nontrivial[np.argmax(np.abs(fp.nontrivial))] if fp.nontrivial.size else 0
        rows.append([*fp.state.round(9), f"{np.real(lam):.6g}" + (
            f"{np.imag(lam):+.3g}i" if abs(np.imag(lam)) > 0 else ""), fp.max_abs, fp.stable,
            fp.stride.get("duty_factor", math.nan), fp.residual])
    print(f"{len(fps)} fixed point(s), beta = {args.beta:g} deg" +
          (f", E = {E:.6g} J" if E is not None else f", touchdown speed {args.speed:g} m/s"))
    if rows:
        print(_table([*names, "lambda", "max|lambda|", "stable", "duty", "residual"], rows))
    print(f"wrote {out / 'fixed_points.json'}, {out / 'return_map.png'}, {out / 'multipliers.png'}")
    return 0


# --- stability-map ------------------------------------------------------------------------
def _cmd_stability_map(args) -> int:
    from slip_envs.analysis.sweeps import SLIPApexSweep, SLIPTouchdownSweep, stability_map

    p = args._parser
    _check_range(p, "--beta-range", args.beta_range)
    if args.sweep == "apex":
        k_range = args.k_range or (5_000.0, 40_000.0)
        spec = SLIPApexSweep(m=args.m, l0=args.l0, g=args.g, total_energy=_energy(args),
                             n_scan=args.n_scan)
    else:
        k_range = args.k_range or (5.0, 40.0)
        spec = SLIPTouchdownSweep(g_tilde=args.g_tilde, n_scan=args.n_scan)
    _check_range(p, "--k-range", k_range)
    if k_range[0] <= 0:
        p.error(f"--k-range must be positive, got {list(k_range)}")
    ks = np.linspace(k_range[0], k_range[1], args.n_k)
    betas = np.deg2rad(np.linspace(args.beta_range[0], args.beta_range[1], args.n_beta))
    if args.scheduler is not None and args.engine != "dask":
        p.error("--scheduler needs --engine dask")
    sm = stability_map(spec, ks, betas, workers=args.workers, progress=not args.no_progress,
                       refine=not args.no_refine,
                       engine=None if args.engine == "process" else args.engine,
                       address=args.scheduler)
    out = _out_dir(args.out)
    files = sm.save(out / "stability_map")
    title = ("SLIP apex map, E = %.6g J" % spec.total_energy if args.sweep == "apex"
             else "SLIP touchdown map (source units), g~ = %g" % args.g_tilde)
    fig = sm.plot(out / "stability_map.png", title=title)
    from slip_envs.analysis.plots import close

    close(fig)
    s = sm.summary()
    print(_table(["cells", "with gait", "stable", "fixed points", "strides", "wall [s]"],
                 [[s["cells"], s["cells_with_gait"], s["cells_stable"], s["fixed_points"],
                   s["strides"], round(s["wall_time_s"], 3)]]))
    rows = []
    for i, k in enumerate(ks):
        st = np.where(sm.stable[i])[0]
        if st.size:
            rows.append([k, math.degrees(betas[st[0]]), math.degrees(betas[st[-1]]),
                         float(np.nanmin(sm.max_abs[i]))])
    if rows:
        step = max(1, len(rows) // 10)
        print(_table([spec.row_name, "beta lo [deg]", "beta hi [deg]", "min max|lambda|"],
                     rows[::step]))
    else:
        print("no stable cell")
    print(f"wrote {files['npz']}, {files['json']}, {out / 'stability_map.png'}")
    return 0


# --- robustness ---------------------------------------------------------------------------
def _cmd_robustness(args) -> int:
    from slip_envs.analysis import plots
    from slip_envs.analysis.fixed_points import find_fixed_point
    from slip_envs.analysis.robustness import basin_line, max_step_height, terrain_survival

    p = args._parser
    model = _slip(args)
    E = _energy(args)
    beta = math.radians(args.beta)
    guess = args.state if args.state else (args.apex_height, args.speed)
    fp = find_fixed_point(model, list(guess), [beta], energy=E)
    if not fp.converged:
        p.error(f"no periodic gait found at beta = {args.beta:g} deg from {list(guess)} "
                f"({fp.failure}); try another --beta or --state")
    out = _out_dir(args.out)
    y_lo = args.l0 * math.sin(beta) + 1e-6
    y_hi = E / (args.m * args.g) - 1e-3
    ys = np.linspace(y_lo, y_hi, args.basin_n)
    basin = basin_line(model, fp.state, ys, "y", action=[beta], energy=E,
                       n_strides=args.max_strides, target=fp.state if fp.stable else None)
    steps = max_step_height(model, fp.state, action=[beta], h_max=args.h_max)
    terrain = terrain_survival(model, fp.state, action=[beta], roughness=args.roughness,
                               seeds=args.seeds, max_strides=args.max_strides)
    lo, hi = basin.interval(fp.state[0])
    report = {"beta_deg": args.beta, "energy": E, "fixed_point": fp.to_dict(),
              "basin_line": {**basin.to_dict(), "interval": [lo, hi]},
              "max_step": {"up": steps.up, "down": steps.down, "up_failure": steps.up_failure,
                           "down_failure": steps.down_failure, "resolution": steps.resolution,
                           "n_after": steps.n_after},
              "terrain": terrain.to_dict()}
    write_json(out / "robustness.json", report)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].scatter(ys, basin.code, c=basin.code, cmap="RdYlGn", vmin=-1, vmax=1, s=12)
    ax[0].axvline(fp.state[0], color="k", lw=0.8, ls="--", label="fixed point")
    ax[0].set_yticks([-1, 0, 1], ["failed", "bounded", "converged"])
    ax[0].set_xlabel("apex height y [m] (on the energy level)")
    ax[0].set_title("basin of attraction along y")
    ax[0].set_ylabel("outcome after the stride budget")
    ax[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), borderaxespad=0.0)
    ax[1].hist(terrain.strides, bins=min(20, max(terrain.strides.size, 1)), color="tab:blue")
    ax[1].set_xlabel(f"strides survived [strides] (cap {terrain.max_strides})")
    ax[1].set_ylabel("seeds [count]")
    ax[1].set_title(f"rough terrain ±{args.roughness:g} m, {terrain.seeds.size} seeds")
    fig.tight_layout()
    fig.savefig(out / "robustness.png", dpi=plots.DPI)
    plots.close(fig)
    print(_table(["y*", "vx*", "max|lambda|", "stable", "basin y lo", "basin y hi", "step up [m]",
                  "step down [m]", "terrain mean", "survived all"],
                 [[fp.state[0], fp.state[1], fp.max_abs, fp.stable, lo, hi, steps.up,
                   steps.down, terrain.mean, terrain.survived_all]]))
    print(f"wrote {out / 'robustness.json'}, {out / 'robustness.png'}")
    return 0


# --- bifurcation -----------------------------------------------------------------------------
def _bif_setup(args) -> dict[str, Any]:
    """Model factory, parameter and start of the bifurcation command."""
    from slip_envs.analysis.continuation import Parameter, Setting
    from slip_envs.analysis.dimensionless import source_si_params
    from slip_envs.analysis.sweeps import SLIPApexSweep, SLIPTouchdownSweep
    from slip_envs.models.slip import SLIPTouchdown

    p = args._parser
    table = BIF_PARAMETERS[args.section]
    if args.parameter not in table:
        p.error(f"--parameter for --section {args.section} must be one of {sorted(table)}, "
                f"got {args.parameter!r}")
    unit, factor, default = table[args.parameter]
    lo, hi = args.range if args.range else default
    _check_range(p, "--range", (lo, hi))
    beta = math.radians(args.beta)
    if args.section == "apex":
        E = _energy(args)
        spec = SLIPApexSweep(m=args.m, l0=args.l0, g=args.g, total_energy=E, n_scan=BIF_SCAN)
        start = {"beta": beta, "k": args.k, "energy": E}[args.parameter]
        name = args.parameter

        def seeds() -> list[Any]:
            from slip_envs.analysis.sweeps import solve_cell

            return solve_cell(spec, args.k, beta)
        model = spec.model(args.k, beta)
        setting = {"model": model, "action": [beta], "energy": E}
        coord = ("y", "apex height y [m]")
    else:
        spec = SLIPTouchdownSweep(g_tilde=args.g_tilde, n_scan=BIF_SCAN)
        start = {"beta": beta, "k_tilde": args.k_tilde, "g_tilde": args.g_tilde}[args.parameter]
        name = {"beta": "beta", "k_tilde": "k"}.get(args.parameter)
        model = spec.model(args.k_tilde, beta)
        if args.parameter == "g_tilde":
            def build(g, k=args.k_tilde, b=beta):
                return Setting(SLIPTouchdown(source_si_params(k, g), speed=1.0), [b])
            name = Parameter("g_tilde", args.g_tilde, build, "-")

        def seeds() -> list[Any]:
            from slip_envs.analysis.sweeps import solve_cell

            return solve_cell(spec, args.k_tilde, beta)
        setting = {"model": model, "action": [beta], "energy": None}
        coord = ("delta", "touchdown velocity angle δ [rad]")
    if not lo * factor <= start <= hi * factor:
        p.error(f"the start value {start / factor:g} {unit} of {args.parameter} is outside "
                f"--range {lo:g} {hi:g}")
    from slip_envs.analysis.fixed_points import find_fixed_point

    def solve(x):
        s = setting
        return find_fixed_point(s["model"], x, s["action"], energy=s["energy"]).state

    return {"solve": solve, "unit": unit, "factor": factor, "range": (lo * factor, hi * factor), "seeds": seeds,
            "parameter": name, "setting": setting, "coord": coord, "start": start}


def _cmd_bifurcation(args) -> int:
    import matplotlib.pyplot as plt

    from slip_envs.analysis import plots
    from slip_envs.analysis.continuation import continue_branch
    from slip_envs.analysis.continuation import on_branches

    su = _bif_setup(args)
    out = _out_dir(args.out)
    fps = su["seeds"]()
    if not fps:
        args._parser.error(f"no periodic gait at the start value of {args.parameter}; try "
                           f"another --beta, --k or --k-tilde")
    branches = []
    for fp in fps:
        if on_branches(branches, su["start"], fp.state, solve=su["solve"]):
            continue
        br = continue_branch(su["setting"]["model"], fp.state, su["parameter"],
                             action=su["setting"]["action"], energy=su["setting"]["energy"],
                             bounds=su["range"], direction="both", switch=not args.no_switch,
                             max_points=args.max_points, progress=not args.no_progress)
        branches.append(br)
    fig, (ax_x, ax_l) = plt.subplots(2, 1, figsize=(7.5, 7.0), sharex=True)
    colours = plt.cm.tab10(np.arange(len(branches)) % 10)
    scale = 1.0 / su["factor"]
    for i, br in enumerate(branches):
        plots.plot_branch(br, ax_state=ax_x, ax_multiplier=ax_l, colour=colours[i],
                          label=f"branch {i + 1}", param_scale=scale)
    from matplotlib.lines import Line2D

    extra = [Line2D([], [], color="k", ls="-", label="stable"),
             Line2D([], [], color="k", ls="--", label="unstable"),
             *[Line2D([], [], color="k", marker=m, ls="none", label=k.replace("_", " "))
               for k, m in plots.BIFURCATION_MARKERS.items()
               if any(b.kind == k for br in branches for b in br.bifurcations)]]
    h, _ = ax_x.get_legend_handles_labels()
    ax_x.legend(handles=h + extra, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                borderaxespad=0.0)
    ax_x.set_ylabel(su["coord"][1])
    ax_l.set_ylabel("nontrivial multiplier λ [-]")
    ax_l.axhline(1.0, color="0.6", lw=0.8)
    ax_l.axhline(-1.0, color="0.6", lw=0.8)
    ax_l.set_ylim(-3.0, 3.0)
    ax_l.set_xlabel(f"{args.parameter} [{su['unit']}]")
    ax_x.set_title(f"SLIP {args.section} map: branches in {args.parameter}")
    fig.tight_layout()
    fig.savefig(out / "bifurcation.png", dpi=plots.DPI, bbox_inches="tight")
    plots.close(fig)
    write_json(out / "bifurcation.json", {
        "section": args.section, "parameter": args.parameter, "unit_shown": su["unit"],
        "si_per_shown_unit": su["factor"], "range_si": list(su["range"]),
        "branches": [b.to_dict() for b in branches]})
    rows = []
    for i, br in enumerate(branches):
        for b in br.bifurcations + [c for ch in br.children for c in ch.bifurcations]:
            rows.append([i + 1, b.kind, b.value * scale, b.accuracy * scale,
                         b.point.nontrivial[0].real if b.point.nontrivial.size else math.nan])
    print(f"{len(branches)} branch(es), {sum(len(b.points) for b in branches)} points, "
          f"{sum(len(b.children) for b in branches)} period-2 branch(es)")
    if rows:
        print(_table(["branch", "kind", f"{args.parameter} [{su['unit']}]", "accuracy",
                      "lambda"], rows))
    print(f"wrote {out / 'bifurcation.json'}, {out / 'bifurcation.png'}")
    return 0


# --- viability -------------------------------------------------------------------------------
def _cmd_viability(args) -> int:
    from slip_envs.analysis.plots import close
    from slip_envs.analysis.viability import hopper_viability, slip_viability

    p = args._parser
    defaults = VIABILITY_GRID[args.model]
    args.n_states = args.n_states or defaults[0]
    args.n_actions = args.n_actions or defaults[1]
    out = _out_dir(args.out)
    if args.model == "slip":
        _check_range(p, "--beta-range", args.beta_range)
        if args.y_range is not None:
            _check_range(p, "--y-range", args.y_range)
        res = slip_viability(_slip(args), _energy(args), n_states=args.n_states,
                             n_actions=args.n_actions, y_range=args.y_range,
                             beta_range_deg=tuple(args.beta_range))
        title = (f"SLIP viability, E = {res.meta['energy']:.6g} J, k = {args.k:g} N/m "
                 f"(apex height x touchdown angle)")
    else:
        from slip_envs.models.hopper import Hopper, HopperParams

        model = Hopper(HopperParams(pitch_control=args.pitch_control))
        res = hopper_viability(model, n_theta=args.n_states, n_theta_dot=args.n_states,
                               n_actions=args.n_actions, theta_max=math.radians(args.theta_max),
                               theta_dot_max=args.theta_dot_max, dx_max=args.dx_max)
        title = (f"hopper pitch viability ({args.pitch_control} control), "
                 f"|theta| <= {args.theta_max:g} deg, |dx| <= {args.dx_max:g} m")
    files = res.save(out / "viability")
    fig = res.plot(out / "viability.png", title=title)
    close(fig)
    s = res.summary()
    scale, unit = res.action_display
    unit = unit or res.action_unit
    lo, hi = s["safe_action_span"]
    print(_table(["cells", "kernel cells", "kernel fraction", "safe pairs", "iterations",
                  "strides", "wall [s]", f"safe {res.action_name} [{unit}]"],
                 [[s["cells"], s["kernel_cells"], s["kernel_fraction"], s["safe_pairs"],
                   s["iterations"], s["strides"], round(s["wall_time_s"], 3),
                   f"{lo * scale:.4g} .. {hi * scale:.4g}"]]))
    if len(res.grid.shape) == 1 and res.kernel.any():
        rows = []
        idx = np.flatnonzero(res.kernel)
        for i in idx[:: max(1, idx.size // 10)]:
            ranges = res.safe_ranges((int(i),))
            rows.append([res.grid.centres[0][i], "; ".join(
                f"{a * scale:.4g}-{b * scale:.4g}" for a, b in ranges)])
        print(_table([f"{res.grid.names[0]} [{res.grid.units[0]}]",
                      f"safe {res.action_name} [{unit}]"], rows))
    print(f"wrote {files['json']}, {files['npz']}, {out / 'viability.png'}")
    return 0


# --- figures ---------------------------------------------------------------------------------
def _figure_names() -> list[str]:
    from slip_envs.analysis.figures import REGISTRY

    return sorted(REGISTRY)


def _cmd_figures(args) -> int:
    from slip_envs.analysis.figures import REGISTRY, build_figures

    unknown = [n for n in (args.only or []) if n not in REGISTRY]
    if unknown:
        args._parser.error(f"unknown figure(s) {unknown}; expected names from "
                           f"{sorted(REGISTRY)}")
    out = _out_dir(args.out)
    report = build_figures(out, args.only, quick=args.quick, progress=not args.no_progress,
                           echo=lambda m: print(m, file=sys.stderr if m.startswith("error")
                                                else sys.stdout))
    errors = {n: r["error"] for n, r in report.items() if "error" in r}
    write_json(out / "figures.json", report)
    if errors:
        print(f"{len(errors)} figure(s) could not be drawn: {', '.join(errors)}", file=sys.stderr)
        return 1
    return 0


# --- parser ---------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m slip_envs.analysis", formatter_class=HELP_FORMAT,
        description="Return-map analysis of the running models: periodic gaits, their "
                    "stability, stability maps and robustness. Each subcommand writes "
                    "JSON and PNG files to --out.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    fp = sub.add_parser("fixed-points", formatter_class=HELP_FORMAT,
                        help="every SLIP periodic gait at one touchdown angle",
                        description="Find every fixed point of the SLIP return map at one "
                                    "touchdown angle (single shooting from a grid of starts), "
                                    "with multipliers and stability. Writes fixed_points.json, "
                                    "return_map.png (with a cobweb) and multipliers.png.")
    fp.add_argument("--beta", type=_angle_deg, default=68.0,
                    help="touchdown angle from the ground [deg]")
    fp.add_argument("--section", choices=("apex", "touchdown"), default="apex",
                    help="apex section on the energy level, or the touchdown section at "
                         "touchdown speed --speed")
    fp.add_argument("--y-range", type=positive_float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="apex heights of the starts [m]")
    fp.add_argument("--delta-range", type=finite_float, nargs=2, metavar=("LO", "HI"),
                    default=(0.01, 1.2), help="touchdown velocity angles of the starts [rad]")
    fp.add_argument("--n-starts", type=positive_int, default=40, help="number of starts")
    fp.add_argument("--tol", type=positive_float, default=1e-12,
                    help="Newton tolerance on the scaled residual")
    _add_slip_options(fp)
    fp.add_argument("--out", default="runs/analysis/fixed_points", help="output directory")
    fp.set_defaults(func=_cmd_fixed_points, _parser=fp)

    sm = sub.add_parser("stability-map", formatter_class=HELP_FORMAT,
                        help="stability map over (k, beta)",
                        description="Sweep leg stiffness and touchdown angle, record every "
                                    "fixed point, its stability and max|lambda|. 'apex': SLIP "
                                    "k [N/m] x beta at fixed energy (Seyfarth's J-shaped region); "
                                    "'touchdown': the source's k~ x beta at fixed g~ (m = l0 = 1, "
                                    "touchdown speed 1). Writes stability_map.npz/.json/.png.")
    sm.add_argument("--sweep", choices=("apex", "touchdown"), default="apex",
                    help="which sweep")
    sm.add_argument("--k-range", type=finite_float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="stiffness range: k [N/m] for apex (default 5000 40000), k~ for "
                         "touchdown")
    sm.add_argument("--beta-range", type=_angle_deg, nargs=2, metavar=("LO", "HI"),
                    default=(50.0, 80.0), help="touchdown angle range [deg]")
    sm.add_argument("--n-k", type=positive_int, default=50, help="stiffness grid points")
    sm.add_argument("--n-beta", type=positive_int, default=50, help="angle grid points")
    sm.add_argument("--n-scan", type=positive_int, default=24,
                    help="starts scanned per cell to bracket fixed points")
    sm.add_argument("--g-tilde", type=positive_float, default=0.2,
                    help="dimensionless gravity g l0/v^2 for --sweep touchdown")
    sm.add_argument("--workers", type=positive_int, default=2,
                    help="worker processes (or workers of a local Dask cluster)")
    sm.add_argument("--engine", choices=("process", "dask"), default="process",
                    help="where the chunks of rows run: a process pool, or Dask (a local "
                         "cluster of --workers processes, or --scheduler; needs the "
                         "[cluster] extra)")
    sm.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a running Dask scheduler, e.g. tcp://host:8786 (--engine dask)")
    sm.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sm.add_argument("--no-refine", action="store_true",
                    help="skip refining the edges of the region with gaits by continuation "
                         "(gaits next to a fold that the scan misses)")
    _add_slip_options(sm, with_k=False, note=", --sweep apex only")
    sm.add_argument("--out", default="runs/analysis/stability_map", help="output directory")
    sm.set_defaults(func=_cmd_stability_map, _parser=sm)

    rb = sub.add_parser("robustness", formatter_class=HELP_FORMAT,
                        help="basin, ground-step and rough-terrain robustness",
                        description="For the SLIP periodic gait at a fixed touchdown angle: "
                                    "the basin of attraction along the apex height on its "
                                    "energy level, the largest single ground step up and down, "
                                    "and strides survived on random terrain over seeds. Writes "
                                    "robustness.json and robustness.png.")
    rb.add_argument("--beta", type=_angle_deg, default=68.0,
                    help="touchdown angle from the ground [deg]")
    rb.add_argument("--state", type=positive_float, nargs=2, metavar=("Y", "VX"), default=None,
                    help="initial guess of the periodic gait (y [m], vx [m/s])")
    rb.add_argument("--basin-n", type=positive_int, default=60,
                    help="apex heights in the basin line")
    rb.add_argument("--max-strides", type=positive_int, default=100,
                    help="stride budget per run")
    rb.add_argument("--h-max", type=positive_float, default=0.5,
                    help="largest ground step probed [m]")
    rb.add_argument("--roughness", type=nonnegative_float, default=0.01,
                    help="terrain: ground heights uniform in ±roughness [m]")
    rb.add_argument("--seeds", type=positive_int, default=20, help="terrain seeds")
    _add_slip_options(rb)
    rb.add_argument("--out", default="runs/analysis/robustness", help="output directory")
    rb.set_defaults(func=_cmd_robustness, _parser=rb)

    bf = sub.add_parser("bifurcation", aliases=["continuation"], formatter_class=HELP_FORMAT,
                        help="bifurcation diagram of SLIP gaits by continuation",
                        description="Find every SLIP periodic gait at the start value of one "
                                    "parameter and follow each branch through the parameter's "
                                    "range by pseudo-arclength continuation: folds and flips "
                                    "located, period-2 branches switched onto at flips. "
                                    "'apex': SLIP in SI units on the energy level (parameter "
                                    "beta [deg], k [N/m] or energy [J]); 'touchdown': the "
                                    "source's dimensionless system (m = l0 = 1, touchdown speed "
                                    "1; beta [deg], k_tilde or g_tilde). Writes bifurcation.png "
                                    "(state and multiplier against the parameter; stable solid, "
                                    "unstable dashed) and bifurcation.json.")
    bf.add_argument("--section", choices=("apex", "touchdown"), default="apex",
                    help="which return map")
    bf.add_argument("--parameter", default="beta",
                    help="what varies: apex: beta, k, energy; touchdown: beta, k_tilde, g_tilde")
    bf.add_argument("--range", type=finite_float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="parameter range in its shown unit (deg, N/m, J or -); default: apex "
                         "beta 60 75, k 10000 40000, energy 1700 1900; touchdown beta 60 80, "
                         "k_tilde 1 30, g_tilde 0.2 1.5")
    bf.add_argument("--beta", type=_angle_deg, default=68.0,
                    help="touchdown angle [deg] (the start value if it is the parameter)")
    bf.add_argument("--k-tilde", type=positive_float, default=17.5,
                    help="dimensionless stiffness k l0^2/(m v^2), --section touchdown")
    bf.add_argument("--g-tilde", type=positive_float, default=0.46,
                    help="dimensionless gravity g l0/v^2, --section touchdown")
    bf.add_argument("--max-points", type=int_arg(2, what="max points"), default=300,
                    help="continuation points per direction of each branch")
    bf.add_argument("--no-switch", action="store_true",
                    help="do not switch onto period-2 branches at flips")
    bf.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    _add_slip_options(bf, note=", --section apex")
    bf.add_argument("--out", default="runs/analysis/bifurcation", help="output directory")
    bf.set_defaults(func=_cmd_bifurcation, _parser=bf)

    vb = sub.add_parser("viability", formatter_class=HELP_FORMAT,
                        help="viability kernel and safe set (state x action grid)",
                        description="The viability kernel (the states from which some action "
                                    "sequence keeps the runner going forever) and the safe "
                                    "set (the state-action pairs that land in it) on a grid, "
                                    "iterated to the fixed point with the vertex-hull rule "
                                    "(slip_envs.analysis.viability). 'slip': apex height on "
                                    "one energy level x touchdown angle beta; 'hopper': the "
                                    "impulse hopper's pitch (theta, theta_dot) x foot "
                                    "placement dx. Writes viability.json/.npz/.png.")
    vb.add_argument("--model", choices=("slip", "hopper"), default="slip", help="which runner")
    vb.add_argument("--n-states", type=int_arg(2, what="state cells"), default=None,
                    help="state cells per coordinate (default: slip 200, hopper 100)")
    vb.add_argument("--n-actions", type=int_arg(2, what="actions"), default=None,
                    help="actions of the grid (default: slip 200, hopper 41)")
    vb.add_argument("--beta-range", type=_angle_deg, nargs=2, metavar=("LO", "HI"),
                    default=(20.0, 89.0),
                    help="slip: touchdown angles from the ground [deg] (= 90 deg minus "
                         "the angle of attack from the vertical)")
    vb.add_argument("--y-range", type=nonnegative_float, nargs=2, metavar=("LO", "HI"),
                    default=None, help="slip: apex heights [m] (default: l0 sin(beta LO) to "
                                       "E/(m g))")
    vb.add_argument("--theta-max", type=real_arg(0.0, 90.0, open_low=True, what="theta max"),
                    default=45.0, help="hopper: the body has fallen beyond this pitch [deg]")
    vb.add_argument("--theta-dot-max", type=positive_float, default=4.0,
                    help="hopper: pitch rates of the grid [rad/s]")
    vb.add_argument("--dx-max", type=positive_float, default=0.1,
                    help="hopper: largest foot placement |dx| [m]")
    vb.add_argument("--pitch-control", choices=("discrete", "continuous"), default="discrete",
                    help="hopper: pitch control of the impulse hopper")
    _add_slip_options(vb, note=", --model slip")
    vb.add_argument("--out", default="runs/analysis/viability", help="output directory")
    vb.set_defaults(func=_cmd_viability, _parser=vb)

    fg = sub.add_parser("figures", formatter_class=HELP_FORMAT,
                        help="draw the project's figures (PNG/GIF + JSON)",
                        description="Draw the registered figures (slip_envs.analysis.figures."
                                    "REGISTRY), each as PNG (GIF for animations) with a JSON of "
                                    "the numbers behind it and, where the source saved numbers, "
                                    "the source's beside the project's. A figure whose builder "
                                    "is not installed is reported as an error (exit status 1).")
    fg.add_argument("--out", default="runs/figures", help="output directory")
    fg.add_argument("--only", nargs="+", metavar="NAME", default=None,
                    help="draw only these figures (default: all); names: "
                         + ", ".join(_figure_names()))
    fg.add_argument("--quick", action="store_true",
                    help="small, fast versions (for tests and a first look)")
    fg.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    fg.set_defaults(func=_cmd_figures, _parser=fg)

    for name in EXTENSIONS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # that module does not exist (yet)
            raise
        mod.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the subcommand; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except ValueError as exc:
        sub = getattr(args, "_parser", parser)
        sub.error(str(exc))  # exits with status 2 and the usage line
    except OSError as exc:  # e.g. --out names an existing file or an unwritable place
        sub = getattr(args, "_parser", parser)
        sub.error(f"cannot write the output (--out {getattr(args, 'out', '?')}): {exc}")
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
