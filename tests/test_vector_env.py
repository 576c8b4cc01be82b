"""The native vector env (slip_envs/envs/vector.py) against N single envs.

The reference is Gymnasium's own SyncVectorEnv over ``gym.make(id, **options)`` envs: an
independent implementation of the autoreset semantics, the per-env seeding, the time
limit and the vector info layout on top of the single env. Every step is compared bit for
bit (observations, rewards, terminations, truncations, infos), through failures and
autoresets, on rough terrain and with kicks (so each sub-env's RNG is consumed as the
single env's), in each autoreset mode, on the loop path and on the batched path.
"""
from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import slip_envs
from slip_envs.envs.slipper import DEFAULT_GAIT_ACTION
from slip_envs.envs.vector import StrideVectorEnv, loop_stride_batch
from slip_envs.models.base import HasStrideBatch, Model, StrideBatch

IDS = sorted(slip_envs.ENV_IDS)
N_ENVS = 5
N_STEPS = 60
#: options that exercise every RNG draw of each env (terrain, kicks)
OPTIONS = {"slip_envs/SLIP-v0": {"roughness": 0.02},
           "slip_envs/SLIPPER-v0": {"roughness": 0.01},
           "slip_envs/Hopper-v0": {"vertical": "spring", "roughness": 0.02, "kick_std": 0.2},
           "slip_envs/FlywheelSLIP-v0": {"roughness": 0.02},
           "slip_envs/SpokedRunner-v0": {"roughness": 0.01}}
SLIP_GAIT_BETA = 1.1596314  # rad: the fixed point of the 1 m / 5 m/s SLIP apex (66.44°)


def _actions(env_id: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """Actions that keep some episodes going and make others fail (or leave the box)."""
    if env_id.endswith("FlywheelSLIP-v0"):  # around the gait's 68 deg
        a = rng.uniform(1.12, 1.26, (n, 1))
    elif env_id.endswith("SpokedRunner-v0"):  # around the passive kappa = 1
        a = rng.uniform(0.6, 1.4, (n, 1))
    elif env_id.endswith("/SLIP-v0"):
        a = rng.uniform(1.1, 1.25, (n, 1))
    elif env_id.endswith("SLIPPER-v0"):
        a = np.asarray(DEFAULT_GAIT_ACTION) + rng.normal(0.0, [0.03, 0.3], (n, 2))
    elif env_id.endswith("Hopper-v0"):
        a = rng.uniform(-0.6, 0.6, (n, 1))
    else:  # an env added later: anywhere in (and a little beyond) its box
        space = gym.make(env_id).action_space
        a = rng.uniform(space.low - 0.1, space.high + 0.1, (n,) + space.shape)
    return a.astype(np.float32)


def _kind(v) -> str:
    """float, bool, str, ...: Python and numpy scalars of one kind alike."""
    if isinstance(v, (bool, np.bool_)):
        return "bool"
    if isinstance(v, (float, np.floating)):
        return "float"
    return type(v).__name__


def _unknown(v) -> bool:
    return v is None or (isinstance(v, (float, np.floating)) and math.isnan(v))


def assert_same_infos(ref: dict, nat: dict, n: int, path: str = "") -> None:
    """Vector infos equal key by key, mask by mask, value by value (NaN == None: the
    native env stores unknown float facts as NaN, SyncVectorEnv as None or NaN)."""
    keys = {k for k in (*ref, *nat) if not k.startswith("_")}
    for key in keys:
        m_ref = ref.get("_" + key, np.zeros(n, bool))
        m_nat = nat.get("_" + key, np.zeros(n, bool))
        assert np.array_equal(m_ref, m_nat), (path + key, m_ref, m_nat)
        if isinstance(ref.get(key), dict):
            assert_same_infos(ref[key], nat[key], n, path + key + ".")
            continue
        for i in np.flatnonzero(m_ref).tolist():
            a, b = ref[key][i], nat[key][i]
            if isinstance(a, np.ndarray):
                assert a.dtype == b.dtype and np.array_equal(a, b), (path + key, i, a, b)
            elif _unknown(a) or _unknown(b):
                assert _unknown(a) and _unknown(b), (path + key, i, a, b)
            else:
                assert a == b and _kind(a) == _kind(b), (path + key, i, a, b)


def _pair(env_id: str, mode: AutoresetMode, n: int = N_ENVS, **options):
    ref = SyncVectorEnv([lambda: gym.make(env_id, **options) for _ in range(n)],
                        autoreset_mode=mode)
    nat = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                       autoreset_mode=mode, **options)
    return ref, nat


def _compare(ref, nat, env_id: str, steps: int, seed, actions=None) -> int:
    """Step both for ``steps`` steps; return how many episodes ended."""
    n = nat.num_envs
    o_ref, i_ref = ref.reset(seed=seed)
    o_nat, i_nat = nat.reset(seed=seed)
    assert o_ref.dtype == o_nat.dtype == np.float32 and np.array_equal(o_ref, o_nat)
    assert_same_infos(i_ref, i_nat, n)
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(steps):
        a = actions(t) if actions is not None else _actions(env_id, rng, n)
        r = ref.step(a)
        v = nat.step(a)
        for x, y, name in zip(r[:4], v[:4], ("obs", "reward", "terminated", "truncated")):
            assert x.dtype == y.dtype and np.array_equal(x, y), (t, name, x, y)
        assert_same_infos(r[4], v[4], n)
        done = r[2] | r[3]
        ended += int(done.sum())
        if nat.autoreset_mode == AutoresetMode.DISABLED and done.any():
            opts = {"reset_mask": done}
            o_ref, i_ref = ref.reset(options=dict(opts))
            o_nat, i_nat = nat.reset(options=dict(opts))
            assert np.array_equal(o_ref, o_nat)
            assert_same_infos(i_ref, i_nat, n)
    return ended


@pytest.mark.parametrize("mode", list(AutoresetMode), ids=lambda m: m.name)
@pytest.mark.parametrize("env_id", IDS)
def test_step_by_step_equal_to_sync_vector_env_of_single_envs(env_id, mode):
    ref, nat = _pair(env_id, mode, **OPTIONS.get(env_id, {}))
    assert isinstance(nat, StrideVectorEnv) and nat.metadata["autoreset_mode"] == mode
    ended = _compare(ref, nat, env_id, N_STEPS, seed=3)
    assert ended >= N_ENVS  # failures and autoresets happened along the way


def test_truncation_after_200_strides_then_autoreset():
    """A stable gait runs into the time limit: truncated at stride 200 on every sub-env,
    then autoreset, exactly as the single envs under Gymnasium's TimeLimit."""
    env_id = "slip_envs/SLIP-v0"
    ref, nat = _pair(env_id, AutoresetMode.NEXT_STEP, n=3, reset_noise=0.001)
    assert nat.max_episode_steps == gym.spec(env_id).max_episode_steps == 200
    beta = np.full((3, 1), SLIP_GAIT_BETA, np.float32)
    seen = []

    def actions(t):
        seen.append(nat.elapsed_steps.copy())
        return beta

    assert _compare(ref, nat, env_id, 203, seed=0, actions=actions) == 3
    assert max(s.max() for s in seen) == 200 and seen[-1].max() <= 2


# ---------------------------------------------------------------------------------
# the batched path
# ---------------------------------------------------------------------------------
class LoopBatchModel:
    """A model with ``stride_batch`` (looping over ``stride``): the batched path of the
    vector env before the models' compiled ``stride_batch`` lands."""

    def __init__(self, model, drop_keys: tuple[str, ...] = ()) -> None:
        self.inner = model
        self.params = model.params
        self.state_names = model.state_names
        self.action_names = model.action_names
        self.conserves_energy = model.conserves_energy
        self.drop_keys = drop_keys
        self.batch_calls = 0

    def stride(self, state, action, *, ground=0.0, record=False):
        return self.inner.stride(state, action, ground=ground, record=record)

    def energy(self, state):
        return self.inner.energy(state)

    def stride_batch(self, states, actions, grounds=None) -> StrideBatch:
        self.batch_calls += 1
        grounds = np.zeros(len(states)) if grounds is None else grounds
        keys = ("stride_length", "energy", "hip_work", "impact_loss", "spoke")
        b = loop_stride_batch(self.inner, states, actions, grounds, keys)
        for k in self.drop_keys:
            del b.info[k]
        return b


@pytest.mark.parametrize("env_id", IDS)
def test_batched_path_equals_the_single_envs(env_id):
    ref, nat = _pair(env_id, AutoresetMode.NEXT_STEP, **OPTIONS.get(env_id, {}))
    model = LoopBatchModel(nat.model)
    assert isinstance(model, Model) and isinstance(model, HasStrideBatch)
    nat.model = model
    assert _compare(ref, nat, env_id, 30, seed=8) > 0
    assert model.batch_calls > 0


def test_a_batch_without_an_info_key_falls_back_to_the_loop_with_a_warning():
    env_id = "slip_envs/SLIPPER-v0"
    ref, nat = _pair(env_id, AutoresetMode.NEXT_STEP)
    nat.model = LoopBatchModel(nat.model, drop_keys=("hip_work",))
    with pytest.warns(RuntimeWarning, match=r"no \['hip_work'\].*falling back"):
        _compare(ref, nat, env_id, 10, seed=2)
    assert nat.model.batch_calls == 1  # asked once, then the loop


# ---------------------------------------------------------------------------------
# seeding, options, bad input
# ---------------------------------------------------------------------------------
def test_seed_list_and_reseeding_equal_single_envs():
    env_id = "slip_envs/SLIP-v0"
    seeds = [7, 123, 0, 9]
    kw = {"roughness": 0.005, "reset_noise": 0.01}  # gentle: no episode ends here
    nat = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(env_id, **kw) for _ in seeds]
    obs, _ = nat.reset(seed=seeds)
    ref = np.stack([e.reset(seed=s)[0] for e, s in zip(singles, seeds)])
    assert np.array_equal(obs, ref)
    a = np.full((4, 1), SLIP_GAIT_BETA, np.float32)
    for _ in range(5):
        o, r, term, trunc, _ = nat.step(a)
        assert not (term.any() or trunc.any())
        expect = [e.step(a[0]) for e in singles]
        assert np.array_equal(o, np.stack([x[0] for x in expect]))
        assert r.tolist() == [x[1] for x in expect]
    # reset without a seed continues each sub-env's RNG, as the single env does
    assert np.array_equal(nat.reset()[0], np.stack([e.reset()[0] for e in singles]))
    with pytest.raises(ValueError, match="num_envs = 4"):
        nat.reset(seed=[1, 2])


def test_reset_options_state_and_reset_mask():
    env_id = "slip_envs/SLIP-v0"
    nat = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    obs, info = nat.reset(seed=0, options={"state": [1.1, 5.0]})
    np.testing.assert_array_equal(info["state"], [[1.1, 5.0]] * 3)
    rows = [[1.0, 5.0], [1.2, 4.0], [0.9, 6.0]]
    obs, info = nat.reset(options={"state": rows})
    np.testing.assert_array_equal(info["state"], rows)
    np.testing.assert_array_equal(obs, np.float32(rows))
    mask = np.array([False, True, False])
    obs2, info2 = nat.reset(seed=5, options={"reset_mask": mask})
    assert info2["_state"].tolist() == [False, True, False]
    np.testing.assert_array_equal(obs2[[0, 2]], obs[[0, 2]])
    single = gym.make(env_id)
    np.testing.assert_array_equal(obs2[1], single.reset(seed=5 + 1)[0])  # sub-env 1: seed + 1
    for options, match in [
        ({"sate": [1.0, 5.0]}, r"unknown reset option\(s\) \['sate'\]"),
        ({"state": [10.0, 50.0]}, r"outside the observation box"),
        ({"state": [rows[0], [0.0, 5.0], rows[2]]},
         r"options\['state'\]\[1\] = \[0\.0, 5\.0\] is not a physical state"),
        ({"state": [[1.0, 5.0]] * 2}, r"shape \(3, 2\)"),
        ({"reset_mask": [True, False, True]}, r"reset_mask.*bool numpy array"),
        ("state", r"options must be None or a dict"),
    ]:
        with pytest.raises(ValueError, match=match):
            nat.reset(options=options)


def test_bad_actions_and_keywords():
    env_id = "slip_envs/SLIP-v0"
    nat = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded):
        nat.step(np.ones((3, 1), np.float32))
    nat.reset(seed=0)
    bad = np.full((3, 1), SLIP_GAIT_BETA)
    bad[1, 0] = np.nan
    for actions, match in [
        (bad, r"actions must be finite: row 1 is \[nan\]"),
        (np.ones((3, 2)), r"actions must have shape \(3, 1\)"),
        (np.ones(3), r"shape \(3, 1\)"),
        (np.ones((3, 1), bool), r"real numbers.*bool"),
        ([["1.1"]] * 3, r"real numbers"),
        (None, r"real numbers.*None"),
    ]:
        with pytest.raises(ValueError, match=match):
            nat.step(actions)
    o, r, term, trunc, info = nat.step(np.full((3, 1), 2.0))  # clipped, as the single env
    assert info["action_clipped"].all()
    for kwargs, match in [({"num_envs": 0}, "num_envs"), ({"autoreset_mode": "sometimes"},
                                                          "autoreset_mode"),
                          ({"max_episode_steps": 0}, "max_episode_steps"),
                          ({"roughness": -1.0}, "roughness")]:
        with pytest.raises(ValueError, match=match):
            gym.make_vec(env_id, **{"num_envs": 2, **kwargs},
                         vectorization_mode="vector_entry_point")


def test_disabled_autoreset_needs_a_masked_reset():
    nat = gym.make_vec("slip_envs/SLIP-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       autoreset_mode=AutoresetMode.DISABLED)
    nat.reset(seed=0, options={"state": [0.5, 5.0]})
    _, _, term, _, info = nat.step(np.full((2, 1), 1.4, np.float32))  # no touchdown
    assert term.all() and info["failure"].tolist() == ["no_touchdown"] * 2
    with pytest.raises(ValueError, match=r"reset_mask"):
        nat.step(np.full((2, 1), 1.2, np.float32))


# ---------------------------------------------------------------------------------
# rendering sub-env 0
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_render_is_sub_env_0_frame(env_id):
    """The vector env's frame is, pixel for pixel, the single env's with the same seed and
    actions: after reset, after steps, after a failure and its autoreset."""
    nat = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                       render_mode="rgb_array")
    single = gym.make(env_id, render_mode="rgb_array")
    nat.reset(seed=4)
    single.reset(seed=4)
    assert np.array_equal(nat.render(), single.render())
    u = single.unwrapped
    # two strides near the gait, then the box's low corner until sub-env 0 fails
    # (SLIP, SLIPPER: reversed; Hopper: pitch_limit), then its autoreset
    sequence = [u.nominal_action()] * 2 + [u.action_space.low] * 3
    autoreset, failed = False, False
    for action in sequence:
        a = np.tile(np.asarray(action, np.float32), (2, 1))
        if autoreset:
            single.reset()
        else:
            single.step(a[0])
        _, _, term, trunc, _ = nat.step(a)
        assert np.array_equal(nat.render(), single.render())
        autoreset = bool(term[0] or trunc[0])
        failed |= autoreset
        if failed and not autoreset:
            break  # the autoreset frame was compared
    assert failed
    assert gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point").render() \
        is None
    nat.close()


def test_human_render_mode_is_accepted():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nat = gym.make_vec("slip_envs/SLIP-v0", num_envs=2, render_mode="human",
                           vectorization_mode="vector_entry_point")
        nat.reset(seed=0)
        nat.step(np.full((2, 1), SLIP_GAIT_BETA, np.float32))
        assert nat.render() is None
        nat.close()


# ---------------------------------------------------------------------------------
# the vectorized pieces against what they replace: math's functions, each Generator
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "map"])
def test_exp_each_and_sin_each_equal_math_bit_for_bit(monkeypatch, compiled):
    """The rewards (exp) and the spoked runner's energies (sin) of the vector env must be
    the single env's bit for bit: each element as math.exp / math.sin gives it (np.exp
    differs in the last bit for a few percent of these arguments)."""
    from slip_envs.envs import base

    monkeypatch.setattr(base, "_COMPILED_ELEMENTWISE", compiled)
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-745.0, 0.0, 20_000), rng.uniform(-3.0, 3.0, 20_000),
                        rng.uniform(-1e-9, 1e-9, 2_000), [0.0, -0.0, np.nan, -1e308]])
    for each, fn in [(base.exp_each, math.exp), (base.sin_each, math.sin)]:
        ref = np.array([fn(v) for v in x.tolist()])
        got = each(x[::2])  # a strided view too
        assert got.dtype == np.float64 and got.shape == x[::2].shape
        assert np.array_equal(got.view(np.int64), ref[::2].view(np.int64))
        assert np.array_equal(each(x).view(np.int64), ref.view(np.int64))
    assert base.exp_each(np.empty(0)).shape == (0,)


def _twins(n: int, seed: int = 11):
    """SubEnvRNGs over n sub-envs and, separately, n single Generators seeded alike."""
    from gymnasium.utils import seeding

    from slip_envs.envs.vector import SubEnvRNGs

    rngs = SubEnvRNGs(n)
    for i in range(n):
        rngs.seed(i, seed + i)
    return rngs, [seeding.np_random(seed + i)[0] for i in range(n)]


def _bits(values) -> list[int]:
    return np.asarray(values, dtype=np.float64).view(np.int64).tolist()


def test_sub_env_draws_equal_each_generators_own_calls():
    """Draws over rows (any subset, any order), interleaved uniform and normal, equal the
    same calls on each row's own Generator bit for bit, and leave every generator where
    those calls leave it (the next raw outputs agree)."""
    n = 40
    rngs, single = _twins(n)
    order = np.random.default_rng(0)
    for t in range(30):
        rows = order.permutation(n)[: order.integers(1, n + 1)]
        low, high = sorted(order.uniform(-1.0, 1.0, 2).tolist())
        draws = rngs.draws(rows)
        if t % 3 == 2:
            scale = float(order.uniform(0.01, 2.0))
            got = draws.normal(0.0, scale)
            ref = [single[i].normal(0.0, scale) for i in rows.tolist()]
        else:
            got = draws.uniform(low, high)
            ref = [single[i].uniform(low, high) for i in rows.tolist()]
        assert got.shape == (rows.size,) and _bits(got) == _bits(ref)
    for i in range(n):
        assert rngs[i].bit_generator.random_raw(3).tolist() == \
            single[i].bit_generator.random_raw(3).tolist()


def test_sub_env_draws_seed_unseeded_generators_and_serve_other_bit_generators():
    """A sub-env without a generator gets one from entropy on its first draw (as
    gym.Env.np_random); a generator of another bit generator (no shared C next_double)
    is drawn through its own methods, with the same results."""
    from slip_envs.envs.vector import SubEnvRNGs

    fresh = SubEnvRNGs(3)
    fresh.draws(np.array([2])).uniform(0.0, 1.0)
    assert fresh._gens[2] is not None and fresh._gens[0] is None
    rngs, single = _twins(4)
    rngs._set(1, np.random.Generator(np.random.MT19937(3)))
    single[1] = np.random.Generator(np.random.MT19937(3))
    assert not rngs._one_kind
    rows = np.array([3, 1, 0, 2])
    for _ in range(3):
        got = rngs.draws(rows).uniform(-0.2, 0.3)
        assert _bits(got) == _bits([single[i].uniform(-0.2, 0.3) for i in rows.tolist()])


def test_sub_env_rngs_copies_draw_from_their_own_generators():
    """A deepcopy or pickle of the generators (as of a whole vector env) draws what the
    original would, from its own copies: the original's generators stay untouched."""
    import copy
    import pickle

    rngs, single = _twins(6)
    rows = np.arange(6)
    rngs.draws(rows).uniform(0.0, 1.0)
    for s in single:
        s.uniform(0.0, 1.0)
    for twin in (copy.deepcopy(rngs), pickle.loads(pickle.dumps(rngs))):
        before = [g.bit_generator.state for g in rngs._gens]
        got = twin.draws(rows).uniform(-1.0, 1.0)
        assert [g.bit_generator.state for g in rngs._gens] == before
        ref = [copy.deepcopy(s).uniform(-1.0, 1.0) for s in single]
        assert _bits(got) == _bits(ref)
    nat = gym.make_vec("slip_envs/SLIP-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       roughness=0.01)
    nat.reset(seed=1)
    twin = copy.deepcopy(nat)
    a = np.full((3, 1), SLIP_GAIT_BETA, np.float32)
    for _ in range(3):
        mine, theirs = nat.step(a), twin.step(a)
        assert np.array_equal(mine[0], theirs[0])
        assert np.array_equal(mine[4]["ground"], theirs[4]["ground"])
