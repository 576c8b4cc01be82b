"""The fuzzer's harness (tools/fuzz) can fail: deliberately wrong models are reported.

Each wrong model wraps SLIP (whatever its kernel's own accuracy) and breaks one rule of
the contract: a successful state perturbed by 1e-6, NaN passed off as a success, a
stride that sleeps, an exception on valid input, a failure name outside FAILURES, a
negative time, accepting bad input. A correct toy model with an exact reference gives
no anomaly at all (the harness does not cry wolf). The closed-form flight search is
checked against a dense brute-force scan. Quick: a few hundred strides per case, one
process.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from fuzz import cases as FC  # noqa: E402
from fuzz import checks as CK  # noqa: E402
from fuzz import oracle as OR  # noqa: E402
from fuzz import references as RF  # noqa: E402
from fuzz.runner import Options, format_report, run, select  # noqa: E402
from slip_envs.models import SLIP, SLIPParams  # noqa: E402
from slip_envs.models.base import (  # noqa: E402
    Stride,
    as_vector,
    check_nonnegative,
    check_positive,
)

QUICK = dict(strides=240, block=60, reference_sample=40, oracle_sample=0, workers=1,
             json_path=None, time_budget=60.0)


class Wrapper:
    """SLIP with one rule broken by ``mutate(stride, state, action) -> Stride``."""

    state_names = ("y", "vx")
    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, inner: SLIP, mutate) -> None:
        self.inner = inner
        self.params = inner.params
        self.mutate = mutate

    def stride(self, state, action, *, ground: float = 0.0, record: bool = False) -> Stride:
        s = self.inner.stride(state, action, ground=ground)
        return self.mutate(s, np.asarray(state, float), self.params)

    def energy(self, state) -> float:
        return self.inner.energy(state)


def perturb(s: Stride, x, p) -> Stride:
    if s.failure is None:
        units = np.array([p.l0, math.sqrt(p.g * p.l0)])
        s.state = s.state + 1e-6 * np.maximum(np.abs(s.state), units)
    return s


def nan_success(s: Stride, x, p) -> Stride:
    if s.failure is None:
        s.state = np.full(2, np.nan)
    return s


def _marked(x) -> bool:
    """A deterministic 1-in-20 choice of strides by their input."""
    return int(abs(float(x[1])) * 1e9) % 20 == 0


def sleepy(s: Stride, x, p) -> Stride:
    if _marked(x):  # 60 ms of work (CPU time: the fuzz times strides in thread time)
        t_end = time.thread_time() + 0.06
        while time.thread_time() < t_end:
            pass
    return s


def raises(s: Stride, x, p) -> Stride:
    if _marked(x):
        raise RuntimeError("deliberate")
    return s


def bad_name(s: Stride, x, p) -> Stride:
    if s.failure is not None:
        s.failure = "tripped"
    return s


def negative_time(s: Stride, x, p) -> Stride:
    if s.failure is None:
        s.t_stance = -abs(s.t_stance)
    return s


class Lenient(Wrapper):
    """Never validates: bad input is accepted (or fails with the wrong error)."""

    def stride(self, state, action, *, ground=0.0, record=False) -> Stride:
        try:
            return super().stride(state, action, ground=ground)
        except ValueError:
            return Stride(np.full(2, np.nan), "fell", math.nan, math.nan, {})


def wrapped_case(name: str, mutate, cls=Wrapper) -> FC.Case:
    def build(rng):
        b = FC.CASES_BY_NAME["SLIP"].build(rng)
        b.model = cls(b.model, mutate)
        b.src = f"{name}({b.src})"
        return b
    base = FC.CASES_BY_NAME["SLIP"]
    return FC.Case(name, build, base.sample, energy=base.energy, conserves=base.conserves,
                   reference=base.reference, oracle=base.oracle, cheap_oracle=True)


# --- a correct toy model and its exact reference ---------------------------------------------
class Toy:
    """An exact 'model': the apex state is returned unchanged after a fixed stride."""

    state_names = ("y", "vx")
    action_names = ("beta",)
    conserves_energy = True

    def __init__(self, params: SLIPParams) -> None:
        self.params = params

    def stride(self, state, action, *, ground: float = 0.0, record: bool = False) -> Stride:
        x = as_vector(state, 2, "state", self.state_names)
        beta = as_vector(action, 1, "action", self.action_names)[0]
        if not 0.0 < beta < math.pi:
            raise ValueError(f"beta must be in (0, pi), got {beta!r}")
        if not (isinstance(ground, float) and ground == 0.0):
            raise ValueError("flat ground only")
        return Stride(x.copy(), None, 0.1, 0.2, {"energy": 1.0})

    def energy(self, state) -> float:
        return 0.0


def toy_reference(model, x, a, g) -> RF.RefResult:
    return RF.RefResult(frozenset({None}), np.array(x, float))


def toy_case() -> FC.Case:
    base = FC.CASES_BY_NAME["SLIP"]

    def build(rng):
        b = base.build(rng)
        b.model = Toy(b.model.params)
        b.src = f"Toy({b.model.params!r})"
        return b

    def sample(rng, b, n):
        X, U, _ = base.sample(rng, b, n)
        return X, U, None

    return FC.Case("Toy", build, sample, energy=base.energy, conserves=base.conserves,
                   reference=toy_reference)


# ----------------------------------------------------------------------------------------------
def _run(case: FC.Case, **kw):
    return run(Options(**{**QUICK, **kw}), cases=[case], progress=False)


def test_a_correct_model_gives_no_anomaly():
    rep = _run(toy_case())
    assert rep.anomaly_count() == 0, format_report(rep)
    assert rep.exit_code == 0
    assert rep.reference["Toy"]["agree_success"] == rep.reference["Toy"]["compared"] > 0
    assert rep.acc["Toy"].counts[("energy", "checked")] > 200  # (not the overflowing ones)
    assert rep.acc["Toy"].counts[("bad_input", "checked")] > 30


def test_both_phases_show_progress(capsys):
    """The stride phase and the reference phase (up to the 900 s budget in the full run)
    each print progress lines."""
    run(Options(**QUICK), cases=[toy_case()], progress=True)
    out = capsys.readouterr().out
    assert "  strides: " in out
    lines = [ln for ln in out.splitlines() if ln.startswith("  references: ")]
    assert 1 <= len(lines) <= 11 and "0 disagreements" in lines[-1]


def test_a_perturbed_success_is_reported_by_the_reference_and_the_energy():
    rep = _run(wrapped_case("Perturbed", perturb))
    ref = rep.reference["Perturbed"]
    assert ref.get("agree_success", 0) == 0
    assert ref["reference_state"] > 0
    checked = rep.acc["Perturbed"].counts[("energy", "checked")]
    assert checked > 0 and rep.anomaly_count(kind="energy") >= 0.9 * checked
    assert rep.exit_code == 1
    rs = [a for a in rep.anomalies if a.kind == "reference_state"]
    assert "Perturbed(SLIP(SLIPParams(" in rs[0].repro and ".stride([" in rs[0].repro


def test_nan_passed_off_as_a_success_is_reported():
    rep = _run(wrapped_case("NaNSuccess", nan_success))
    ok = rep.acc["NaNSuccess"].outcomes["ok"]
    assert ok > 0 and rep.anomaly_count(kind="nonfinite_success") == ok


def test_a_slow_stride_is_reported():
    rep = _run(wrapped_case("Sleepy", sleepy))
    assert rep.anomaly_count(kind="slow") >= 1
    assert all(a.result["seconds"] > CK.SLOW for a in rep.anomalies if a.kind == "slow")


def test_exceptions_unknown_names_and_negative_times_are_reported():
    rep = _run(wrapped_case("Raises", raises))
    assert rep.anomaly_count(kind="exception") == rep.acc["Raises"].outcomes["exception"] > 0
    rep = _run(wrapped_case("BadName", bad_name))
    assert rep.anomaly_count(kind="unknown_failure") == rep.acc["BadName"].outcomes["other"] > 0
    rep = _run(wrapped_case("Negative", negative_time))
    assert rep.anomaly_count(kind="negative_time") >= rep.acc["Negative"].outcomes["ok"] > 0


def test_accepting_bad_input_is_reported():
    rep = _run(wrapped_case("Lenient", lambda s, x, p: s, cls=Lenient), strides=60,
               reference_sample=0)
    bad = [a for a in rep.anomalies if a.kind == "bad_input"]
    assert len(bad) > 10
    assert any("state[0] = nan" in a.detail for a in bad)


def test_reproducers_rebuild_the_stride():
    import slip_envs.models as models
    scope = {n: getattr(models, n) for n in models.__all__}
    b = FC.CASES_BY_NAME["SLIP"].build(np.random.default_rng(3))
    x, a = np.array([1.0 / 3.0, 2.0 ** 0.5]), np.array([1.1])
    src = CK.reproducer(b.src, x, a, 0.01)
    r1 = eval(src, scope)  # noqa: S307
    r2 = b.model.stride(x, a, ground=0.01)
    assert r1.failure == r2.failure and np.array_equal(r1.state, r2.state, equal_nan=True)
    assert CK.py(math.nan) == "float('nan')" and CK.py(-math.inf) == "-float('inf')"


def test_distance_is_natural_units_and_wraps_angles():
    units = np.array([1.0, 3.0, 1.0])
    # 3.1 and -3.1 + 1e-6 are 2 pi - 6.2 + 1e-6 apart on the circle, relative to 3.1 rad
    assert CK.distance([1.0, 0.0, 3.1], [1.0, 3e-9, -3.1 + 1e-6], units, angles=(2,)) == \
        pytest.approx((6.2 - 1e-6 - 2 * math.pi) / -3.1, rel=1e-6)
    assert CK.distance([2e6, 0.0, 0.0], [2e6 + 2.0, 0.0, 0.0], units) == pytest.approx(1e-6)


def test_model_selection():
    names = [c.name for c in select(("SLIPPER",), FC.CASES)]
    assert names and all(n.startswith("SLIPPER/apex/") for n in names)
    assert len(select(("SLIPPER*",), FC.CASES)) == 12
    with pytest.raises(ValueError, match="no case matches"):
        select(("Nope",), FC.CASES)


@pytest.mark.parametrize("seed", range(6))
def test_first_crossing_matches_a_dense_scan(seed):
    rng = np.random.default_rng(seed)
    g, rho, w = 9.81, rng.uniform(0.05, 0.5), rng.choice([-1, 1]) * rng.uniform(20, 400)
    phi0 = rng.uniform(-math.pi, math.pi)
    a = rho * rng.uniform(0.5, 3.0)  # G(0) = a + rho cos(phi0) may dip below 0 briefly
    a = max(a, -rho * math.cos(phi0) + 1e-3)
    G = OR._ballistic(a, 0.0, g, rho, phi0, w)
    t1 = math.sqrt(2 * (a + rho) / g) + 0.01
    found = OR.first_crossing(G, 0.0, t1, g + rho * w * w, OR._cells(t1, w), 1e-15)
    t = np.linspace(0.0, t1, 4_000_001)
    v = G(t)
    first = t[np.argmax(v <= 0.0)]
    assert found.t == pytest.approx(first, abs=2 * t1 / 4e6)


def test_oracle_finds_a_dip_between_coarse_samples():
    # a spinning pendulum dips the hip below touchdown height for a moment, between
    # samples 0.25 rad apart: the first touchdown is the dip, not the final fall
    pd = OR.Pendulum(rho_f=0.3, rho_b=0.1, l0=1.0, g=9.81)
    beta = math.asin(0.9)
    w = -150.0  # turning backwards: the hip moves forward fast at the dip, the leg loads
    t_min = math.pi / abs(w)  # phi = -pi there: hip at y - 0.3
    y = 0.9 + 0.3 + 0.5 * 9.81 * t_min ** 2 - 1e-4
    v = OR.slipper_apex_flight(pd, [y, 3.0, 0.0, w], beta, 0.0)
    assert v.tokens == {"stance"}
    assert v.t_touchdown == pytest.approx(t_min, rel=2e-2)


# --- the spoked-runner entries pick up models of those names when they appear ---------------
def _spoked_stand_ins():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class SpokedParams:
        m: float = 80.0
        k: float = 20_000.0
        l0: float = 1.0
        g: float = 9.81
        r_g: float = 0.2
        d: int = 4

        def __post_init__(self):
            check_positive(self, "m", "k", "l0", "g")
            check_nonnegative(self, "r_g")

    class StandIn:
        """Keeps its state on flat ground (energy unchanged: passes the dissipation check)."""

        conserves_energy = False

        def __init__(self, params=None):
            self.params = params or SpokedParams()

        def stride(self, state, action, *, ground=0.0, record=False):
            x = as_vector(state, len(self.state_names), "state", self.state_names)
            u = as_vector(action, 1, "action", self.action_names)
            if self.action_names == ("beta",) and not 0.0 < u[0] < math.pi:
                raise ValueError("beta must be in (0, pi)")
            if self.action_names == ("kappa",) and not 0.1 <= u[0] <= 10.0:
                raise ValueError("kappa must be in [0.1, 10]")
            if self.state_names[0] == "theta" and not (0.0 < x[0] < math.pi and x[1] > 0.0):
                raise ValueError("theta must be in (0, pi) and l_dot > 0")
            if not (isinstance(ground, float) and math.isfinite(ground)):
                raise ValueError("ground must be a finite float")
            if ground != 0.0:  # (a kept state would gain m g ground): a named failure
                return Stride(np.full(x.size, np.nan), "no_touchdown", math.nan, math.nan, {})
            return Stride(x.copy(), None, 0.1, 0.2, {})

        def energy(self, state):
            return 0.0

    class FlywheelSLIP(StandIn):
        state_names = ("y", "vx", "omega")
        action_names = ("beta",)

    class SpokedRunner(StandIn):
        state_names = ("theta", "l_dot", "theta_dot")
        action_names = ("kappa",)

    return FlywheelSLIP, SpokedRunner


def test_spoked_entries_run_when_the_models_exist(monkeypatch):
    import slip_envs.models as models
    # (the out-of-range stride calls of the real SpokedRunner entry are source text that
    # names the real classes: not for the stand-ins)
    cases = [FC.CASES_BY_NAME["FlywheelSLIP"],
             dataclasses.replace(FC.CASES_BY_NAME["SpokedRunner"], bad_ctor=None)]
    fly, spoked = _spoked_stand_ins()
    monkeypatch.setattr(models, "FlywheelSLIP", fly, raising=False)
    monkeypatch.setattr(models, "SpokedRunner", spoked, raising=False)
    rep = run(Options(**{**QUICK, "reference_sample": 0}), cases=cases, progress=False)
    assert not rep.unavailable and not rep.errors
    for name in ("FlywheelSLIP", "SpokedRunner"):  # flat ground: ok; a ground step: no_touchdown
        out = rep.acc[name].outcomes
        assert out["ok"] + out["no_touchdown"] == 120 and out["ok"] >= 60
        assert rep.acc[name].counts[("energy", "checked")] > 50  # (finite energies)
    assert rep.anomaly_count() == 0, format_report(rep)
