"""What every registered env must do, parametrized over ``slip_envs.ENV_IDS`` (envs added
later are covered automatically): both env checkers, seeded determinism, pickling and
copying, types and finite Box bounds, the same info keys on every step, bad actions and
bad reset options rejected with a message saying what is allowed, rendering after reset,
after a step and after a failure (``rgb_array`` here, ``human`` under Agg in a fresh
interpreter), unknown keyword options rejected, ``nominal_state()``, and registration in
fresh interpreters outside the repository with both id forms and the vector entry point.

Env-specific physics lives in the per-env files (test_slip_env.py, ...).
"""
from __future__ import annotations

import copy
import math
import os
import pickle
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import slip_envs
from slip_envs.models.base import FAILURES

IDS = sorted(slip_envs.ENV_IDS)
REPO = Path(__file__).resolve().parents[1]
SUBPROCESS_TIMEOUT_S = 180  # generous: a cold numba cache or a busy machine
#: the only checker warning we accept: SB3's and Gymnasium's advice to normalise the action
#: Box to [-1, 1] (the documented actions are physical: radians, metres)
ALLOWED_WARNING = "symmetric and normalized"
#: info keys every env reports on every step (envs/base.py)
BASE_INFO_KEYS = {"t_stance", "t_flight", "duty_factor", "period", "stride_length", "energy",
                  "failure", "ground", "action_clipped"}
FLOAT_FACTS = ("t_stance", "t_flight", "duty_factor", "period", "stride_length", "energy")
MAX_STEPS_TO_FAIL = 400  # random actions over the whole box end an episode well before this


def _bad_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if ALLOWED_WARNING not in str(w.message)]


def _random_episode(env, seed: int, n: int):
    """Reset with ``seed`` and step with actions drawn from the action box (seeded)."""
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs.tobytes(), repr(sorted(info.items())))]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((obs.tobytes(), r, term, trunc, repr(sorted(info.items()))))
        if term or trunc:
            break
    return out


def _run_to_failure(env, seed: int = 0):
    """Random actions until an episode terminates; every step's (obs, r, term, trunc, info)."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    steps = []
    for _ in range(MAX_STEPS_TO_FAIL):
        step = env.step(env.action_space.sample())
        steps.append(step)
        if step[2]:
            return steps
        if step[3]:
            env.reset()
    raise AssertionError(f"no failure in {MAX_STEPS_TO_FAIL} random steps")


# ---------------------------------------------------------------------------------
# checkers
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # without a render mode the checker also makes one env per declared mode
        # ("human" included: it must work headless)
        gym_check_env(env.unwrapped, skip_render_check=False)
    assert _bad_warnings(caught) == []
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_env_checker(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True, skip_render_check=False)
    assert _bad_warnings(caught) == []
    env.close()


# ---------------------------------------------------------------------------------
# determinism, pickling, copying
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_different_seed_differs(env_id):
    a = _random_episode(gym.make(env_id), 11, 60)
    b = _random_episode(gym.make(env_id), 11, 60)
    c = _random_episode(gym.make(env_id), 12, 60)
    assert a == b
    assert a[0] != c[0]  # the starting state depends on the seed


@pytest.mark.parametrize("clone", [lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy],
                         ids=["pickle", "deepcopy"])
@pytest.mark.parametrize("env_id", IDS)
def test_clone_mid_episode_continues_identically(env_id, clone):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=5, options={"state": env.unwrapped.nominal_state()})
    action = env.unwrapped.nominal_action().astype(np.float32)
    env.step(action)
    env.render()  # a frame drawn (and for "human" a window) must not stop the copy
    twin = clone(env)
    assert twin is not env and twin.unwrapped.np_random is not env.unwrapped.np_random
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = env.action_space.sample() if rng.random() < 0.5 else action
        ours, theirs = env.step(a), twin.step(a)
        assert ours[0].tobytes() == theirs[0].tobytes()
        assert ours[1:4] == theirs[1:4] and repr(ours[4]) == repr(theirs[4])
        if ours[2] or ours[3]:
            break


# ---------------------------------------------------------------------------------
# types, spaces, info keys on every step
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_types_bounds_and_the_same_info_keys_on_every_step(env_id):
    env = gym.make(env_id)
    for space in (env.observation_space, env.action_space):
        assert space.dtype == np.float32
        assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert set(info) == {"state", "ground"} and info["state"].dtype == np.float64
    keys = None
    steps = _run_to_failure(env, seed=1)
    for obs, r, term, trunc, info in steps:
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert type(r) is float and math.isfinite(r)
        assert type(term) is bool and type(trunc) is bool
        assert BASE_INFO_KEYS <= set(info)
        keys = set(info) if keys is None else keys
        assert set(info) == keys  # success or failure: the same keys
        assert type(info["action_clipped"]) is bool and type(info["ground"]) is float
        for key, value in info.items():
            assert value is None or type(value) in (float, bool, str), (key, value)
        if info["failure"] is None:
            for key in FLOAT_FACTS:
                assert type(info[key]) is float and math.isfinite(info[key]), key
    obs, r, term, trunc, info = steps[-1]
    assert term and isinstance(info["failure"], str)
    if info["failure"] in FAILURES:  # a model failure: r = 0, facts None
        assert r == 0.0
        assert info["energy"] is None and info["stride_length"] is None
        assert info["t_flight"] is None and info["period"] is None


@pytest.mark.parametrize("env_id", IDS)
def test_nominal_state_is_a_valid_start(env_id):
    e = gym.make(env_id).unwrapped
    x = e.nominal_state()
    assert x.dtype == np.float64 and x.shape == (len(e.model.state_names),)
    x[0] += 1.0  # a fresh copy each call
    assert not np.array_equal(x, e.nominal_state())
    obs, info = e.reset(options={"state": e.nominal_state()})
    np.testing.assert_array_equal(info["state"], e.nominal_state())
    assert e.observation_space.contains(obs)
    u = e.nominal_action()
    assert u.shape == e.action_space.shape
    assert e.action_space.contains(u.astype(np.float32))


# ---------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------
def _bad_actions(shape):
    m = shape[0]
    return [
        (np.full(shape, np.nan, np.float32), r"finite.*nan"),
        (np.full(shape, np.inf), r"finite.*inf"),
        (None, r"real numbers.*None.*NoneType"),
        (True, r"real numbers.*True.*bool"),
        ("0.5", r"real numbers.*'0\.5'.*str"),
        (np.full(shape, 1 + 0.5j), r"real numbers.*complex"),
        (np.full(shape, True), r"real numbers.*bool"),
        (np.array([0.5] * m, dtype=object), r"real numbers.*object"),
        ([True] * m, r"real numbers.*True.*bool"),
        (np.zeros(m + 1, np.float32), r"shape \(%d,\).*got shape \(%d,\)" % (m, m + 1)),
        (np.zeros((1, m), np.float32), r"shape \(%d,\)" % m),
        (np.zeros(0, np.float32), r"shape"),
    ]


@pytest.mark.parametrize("env_id", IDS)
def test_bad_actions_are_value_errors_naming_value_and_type(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    for bad, match in _bad_actions(env.action_space.shape):
        with pytest.raises(ValueError, match=match):
            env.unwrapped.step(bad)
    # the env is unharmed and still accepts the plain forms: float32, float64, ints, lists
    u = env.unwrapped.nominal_action()
    for good in (u.astype(np.float32), u, u.tolist()):
        env.reset(seed=0)
        assert env.step(good)[4]["action_clipped"] is False


def _bad_options(e):
    n = len(e.model.state_names)
    high = e.observation_space.high.astype(np.float64)
    low = e.observation_space.low.astype(np.float64)
    nominal = e.nominal_state()
    above = nominal.copy()
    above[0] = 2.0 * high[0] + 1.0
    below = nominal.copy()
    below[n - 1] = low[n - 1] - 1.0
    name0 = e.model.state_names[0]
    return [
        ("state", r"options must be None or a dict.*'state'.*got 'state' \(str\)"),
        ([1.0] * n, r"options must be None or a dict"),
        ({"sate": nominal}, r"unknown reset option\(s\) \['sate'\]; allowed: 'state'"),
        ({"state": nominal, "seed": 1}, r"unknown reset option\(s\) \['seed'\]"),
        ({"state": above}, rf"{name0} = .* outside the observation box; allowed: {name0} in \["),
        ({"state": below}, r"outside the observation box; allowed:"),
        ({"state": nominal[:-1]}, r"shape \(%d,\)" % n),
        ({"state": [math.nan] * n}, r"finite"),
        ({"state": [True] * n}, r"real numbers.*bool"),
        ({"state": None}, r"real numbers.*None"),
    ]


@pytest.mark.parametrize("env_id", IDS)
def test_bad_reset_options_are_value_errors_saying_what_is_allowed(env_id):
    env = gym.make(env_id)
    for options, match in _bad_options(env.unwrapped):
        with pytest.raises(ValueError, match=match):
            env.reset(seed=0, options=options)
    # empty options and None are a random start; the nominal state is accepted
    for options in (None, {}):
        env.reset(seed=0, options=options)
    env.reset(options={"state": env.unwrapped.nominal_state()})


@pytest.mark.parametrize("env_id", IDS)
def test_a_rejected_reset_changes_nothing(env_id):
    """Options are checked before the seed is applied: after a rejected reset the RNG
    stream and the episode are those of the last good reset."""
    env, twin = gym.make(env_id), gym.make(env_id)
    env.reset(seed=1)
    twin.reset(seed=1)
    with pytest.raises(ValueError):
        env.reset(seed=2, options={"sate": None})
    assert env.reset()[0].tobytes() == twin.reset()[0].tobytes()


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_keyword_option_is_a_value_error_listing_the_allowed_ones(env_id):
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['roughnes'\]; allowed: .*"
                                         r"roughness"):
        gym.make(env_id, roughnes=0.01)
    with pytest.raises(ValueError, match=r"unknown option\(s\)"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", roughnes=0.01)


@pytest.mark.parametrize("env_id", IDS)
def test_params_with_an_unknown_field_is_a_value_error(env_id):
    with pytest.raises(ValueError, match="allowed fields"):
        gym.make(env_id, params={"no_such_field": 1.0})


@pytest.mark.parametrize("env_id", IDS)
def test_bad_render_mode_is_a_value_error_listing_the_modes(env_id):
    env_cls = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point)
    with pytest.raises(ValueError, match=r"render_mode must be one of \['rgb_array', 'human'\]"):
        env_cls(render_mode="bogus")


def test_unknown_env_id_is_gymnasiums_clear_error():
    with pytest.raises(gym.error.Error, match="SLIPX"):
        gym.make("slip_envs/SLIPX-v0")


# ---------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------
def _check_frame(frame):
    assert isinstance(frame, np.ndarray)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 50 and frame.shape[1] > 50
    assert frame.min() < frame.max()  # something is drawn


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_render_after_reset_step_and_failure(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    e = env.unwrapped
    nominal = e.nominal_state()
    env.reset(seed=0, options={"state": nominal})
    at_reset = env.render()
    _check_frame(at_reset)
    # the reset frame draws the state: another start state gives another picture
    other = nominal.copy()
    other[0] = 0.5 * (nominal[0] + e.observation_space.high[0])
    env.reset(options={"state": other})
    assert not np.array_equal(env.render(), at_reset)
    env.reset(seed=0, options={"state": nominal})
    env.step(e.nominal_action().astype(np.float32))
    after_step = env.render()
    _check_frame(after_step)
    assert after_step.shape == at_reset.shape and not np.array_equal(after_step, at_reset)
    steps = _run_to_failure(env, seed=2)  # random actions: SLIPPER-v0 used to crash here
    assert steps[-1][2]
    _check_frame(env.render())
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_no_render_mode_renders_none(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    assert env.render() is None


def _run(tmp_path: Path, code: str, extra_env: dict[str, str] | None = None) -> str:
    """Run ``code`` in a fresh interpreter with cwd = tmp_path (outside the repository,
    so nothing is importable by accident from the working directory); return stdout."""
    assert REPO not in tmp_path.resolve().parents and tmp_path.resolve() != REPO
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(code))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(extra_env or {})
    proc = subprocess.run([sys.executable, "-W", "error::UserWarning", str(script)],
                          cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc.stdout


def test_human_render_mode_under_agg(tmp_path):
    """render_mode="human": a matplotlib window, non-blocking; headless (Agg) it draws,
    shows nothing and neither fails nor warns (UserWarnings are errors in the child)."""
    out = _run(tmp_path, f"""
        import gymnasium as gym, numpy as np, slip_envs
        import matplotlib
        import matplotlib.pyplot as plt
        assert matplotlib.get_backend().lower() == "agg"
        for env_id in {IDS!r}:
            env = gym.make(env_id, render_mode="human")
            env.reset(seed=0)
            assert env.render() is None
            env.action_space.seed(0)
            for _ in range(4):
                obs, r, term, trunc, info = env.step(env.action_space.sample())
                if term or trunc:
                    env.reset()
            assert len(plt.get_fignums()) == 1
            env.close()
            assert plt.get_fignums() == []
            print("ok", env_id)
    """, {"MPLBACKEND": "Agg"})
    assert out.split() == [w for i in IDS for w in ("ok", i)]


# ---------------------------------------------------------------------------------
# registration
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_registration_in_a_fresh_interpreter_with_both_id_forms(env_id, tmp_path):
    out = _run(tmp_path, f"""
        import sys
        import gymnasium as gym
        assert "slip_envs" not in sys.modules
        env = gym.make("slip_envs:{env_id}")     # imports slip_envs itself
        assert "slip_envs" in sys.modules
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert env.spec.max_episode_steps == 200
        import slip_envs
        plain = gym.make("{env_id}")
        plain.reset(seed=0)
        plain.step(plain.action_space.sample())
        vec = gym.make_vec("{env_id}", num_envs=3, vectorization_mode="vector_entry_point")
        obs, info = vec.reset(seed=0)
        vec.step(vec.action_space.sample())
        print("ok", type(env.unwrapped).__name__, type(vec).__name__, obs.shape[0])
    """)
    cls = slip_envs.ENV_IDS[env_id][0].split(":")[1]
    assert out.split() == ["ok", cls, "StrideVectorEnv", "3"]


@pytest.mark.parametrize("env_id", IDS)
def test_every_id_has_its_vector_entry_point(env_id):
    from slip_envs.envs.vector import vector_entry_point

    spec = gym.spec(env_id)
    entry, max_steps = slip_envs.ENV_IDS[env_id]
    assert spec.entry_point == entry and spec.max_episode_steps == max_steps
    assert spec.vector_entry_point == vector_entry_point(entry)
    spec.to_json()  # string entry points keep the spec serialisable
