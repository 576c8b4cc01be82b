"""Batched policy evaluation (agents/evaluate.py, issue 14.4) and what it rests on.

The reference is the sequential loop ``run_episodes`` (one ``gym.make`` env, one episode
after another, the policy called on one observation at a time): the batched robustness
curve must give the same returns, strides, survival and failures, number for number, for
every registered env id, an analytic baseline and a learned (SB3) policy. Underneath:
``Policy.action_batch`` rows equal to single calls bit for bit; the vector env's
per-sub-env levels equal to single envs made with that level; ``subset`` continuing its
sub-envs exactly.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import slip_envs
from slip_envs.agents import evaluate as E
from slip_envs.agents.baselines import Deadbeat
from slip_envs.agents.disturbance import DISTURBANCES, disturbance
from slip_envs.agents.policy import FunctionPolicy, LinearPolicy, Policy

ENV_IDS = [e for e in slip_envs.ENV_IDS if e in DISTURBANCES]
#: levels of the curve (multiples of the rough level): flat, rough, twice rough
MULTIPLES = (0.0, 1.0, 2.0)
SEEDS = [11, 12, 13, 14]


def _same_curves(seq: list[E.EpisodeStats], bat: list[E.EpisodeStats]) -> None:
    assert len(seq) == len(bat)
    for a, b in zip(seq, bat):
        assert a.seeds == b.seeds and a.level == b.level
        assert np.array_equal(a.returns, b.returns), (a.returns, b.returns)
        assert a.returns.dtype == b.returns.dtype
        assert np.array_equal(a.strides, b.strides) and a.strides.dtype == b.strides.dtype
        assert np.array_equal(a.survived, b.survived) and a.survived.dtype == b.survived.dtype
        assert a.failures == b.failures


def _curves(policy, env_id, seeds=SEEDS):
    seq = E.robustness_curve(policy, env_id, seeds, MULTIPLES, batched=False)
    bat = E.robustness_curve(policy, env_id, seeds, MULTIPLES, batched=True)
    return seq, bat


@pytest.fixture(scope="module")
def baselines():
    from slip_envs.agents.baselines import baselines_for

    out = {}
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        out[env_id] = baselines_for(env_id, env)
        env.close()
    return out


def _cheap_baseline(pols: dict[str, Policy]) -> Policy:
    """A linear baseline if the env has one (their action_batch is vectorized), else the
    first (Deadbeat-like baselines loop and are slow)."""
    linear = [p for p in pols.values() if isinstance(p, LinearPolicy)]
    return linear[0] if linear else next(iter(pols.values()))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_batched_curve_equals_sequential_for_a_baseline(env_id, baselines):
    seq, bat = _curves(_cheap_baseline(baselines[env_id]), env_id)
    _same_curves(seq, bat)
    # the comparison saw both outcomes somewhere (else it would prove little)
    surv = np.concatenate([s.survived for s in seq])
    assert surv.any() and not surv.all()
    assert sum(s.strides.sum() for s in seq) > 50


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_batched_curve_equals_sequential_for_a_learned_policy(env_id):
    pytest.importorskip("stable_baselines3")
    import torch as th
    from stable_baselines3 import PPO

    from slip_envs.agents.rl import SB3Policy, _actor_net

    th.manual_seed(0)
    env = gym.make(env_id)
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [32, 32]})
    n = env.observation_space.shape[0]
    x0 = env.unwrapped.nominal_state()
    # normalization statistics around the nominal state: the actions then vary with it
    pol = SB3Policy(_actor_net(model, "ppo"), "ppo", x0, (0.1 * np.maximum(np.abs(x0), 1.0)) ** 2,
                    1e-8, 10.0, env.action_space.low, env.action_space.high, name="ppo")
    env.close()
    seq, bat = _curves(pol, env_id)
    _same_curves(seq, bat)
    assert len({float(r) for s in seq for r in s.returns}) > 1


def test_every_slip_baseline_kind_and_plain_callables(baselines):
    """SLIP's fixed angle (vectorized), a FunctionPolicy (the default loop) and a bare
    function (called per float32 row, as the loop calls it)."""
    env_id = "slip_envs/SLIP-v0"
    lqr = baselines[env_id]["lqr"]
    fn = FunctionPolicy(lambda x: lqr(x) + 0.01 * np.sin(x[0]), name="fn")
    seen_dtypes = set()

    def bare(obs):
        seen_dtypes.add(np.asarray(obs).dtype)
        return np.array([1.2 + 0.01 * float(obs[1])])

    for pol in (baselines[env_id]["fixed_angle"], fn, bare):
        _same_curves(*_curves(pol, env_id, seeds=[3, 4, 5]))
    assert seen_dtypes == {np.dtype(np.float32)}


def test_deadbeat_batched_curve_and_its_statuses(baselines):
    """SLIP's deadbeat (batched scans) over both its branches: roots, and the fallback
    minimisation when the target apex is out of reach (a state of too little energy)."""
    env_id = "slip_envs/SLIP-v0"
    db = baselines[env_id]["deadbeat"]
    assert isinstance(db, Deadbeat)
    short = {"max_episode_steps": 25}  # each stride's action costs a scan and a root
    _same_curves(E.robustness_curve(db, env_id, [21, 22], MULTIPLES, short, batched=False),
                 E.robustness_curve(db, env_id, [21, 22], MULTIPLES, short, batched=True))
    x0 = gym.make(env_id).unwrapped.nominal_state()
    X = np.array([x0, [0.55 * x0[0], x0[1]], [x0[0], 0.5 * x0[1]]])
    statuses = []
    for x in X:
        db(x)
        statuses.append(db.last_status)
    assert "root" in statuses and len(set(statuses)) > 1, statuses
    _rows_equal(db, X)
    assert db.action_batch(np.zeros((0, 2))).shape == (0, 1)


def test_a_policy_with_state_runs_sequentially(baselines):
    class Counting(Policy):
        def __init__(self):
            self.k = 0

        def reset(self):
            self.k = 0

        def action(self, state):
            self.k += 1
            return np.array([1.2 + 0.001 * min(self.k, 5)])

    pol = Counting()
    assert not E.batchable(pol) and E.batchable(baselines["slip_envs/SLIP-v0"]["lqr"])
    assert E.batchable(lambda x: x)
    seq = [E.run_episodes(pol, "slip_envs/SLIP-v0", [1, 2], {"roughness": 0.0})]
    bat = E.robustness_curve(pol, "slip_envs/SLIP-v0", [1, 2], (0.0, 1.0))
    _same_curves(seq, bat[:1])


def test_evaluate_policy_batched_equals_sequential(baselines):
    pol = baselines["slip_envs/Hopper-v0"]["lqr_pd"]
    a = E.evaluate_policy(pol, "slip_envs/Hopper-v0", n_episodes=3, batched=False)
    b = E.evaluate_policy(pol, "slip_envs/Hopper-v0", n_episodes=3)
    _same_curves(a.curve, b.curve)
    assert a.to_report() == b.to_report()


# --- Policy.action_batch: rows equal to single calls, bit for bit ---------------------------
def _rows_equal(pol: Policy, X: np.ndarray) -> None:
    B = pol.action_batch(X)
    S = np.stack([pol(x) for x in X])
    assert B.dtype == np.float64 and B.shape == S.shape
    assert np.array_equal(B, S)


def test_action_batch_rows_equal_single_calls(baselines):
    rng = np.random.default_rng(1)
    for env_id, pols in baselines.items():
        env = gym.make(env_id)
        x0 = env.unwrapped.nominal_state()
        env.close()
        for pol in pols.values():
            # Deadbeat: its scans in one batch, then a root per row (a few rows: each
            # costs DEADBEAT_SCAN strides and a root search)
            sizes = (1, 5) if isinstance(pol, Deadbeat) else (1, 3, 64)
            for n in sizes:
                _rows_equal(pol, x0 * (1.0 + 0.2 * rng.standard_normal((n, x0.size))))
    # clipping and a subclass with a rule of its own (which must not use the vectorized
    # linear map)
    lin = LinearPolicy([1.0, 5.0], [1.2], [[0.3, -0.7]], low=[1.1], high=[1.3])
    X = rng.normal([1.0, 5.0], [0.5, 2.0], (200, 2))
    _rows_equal(lin, X)
    assert np.any(lin.action_batch(X) == 1.1) and np.any(lin.action_batch(X) == 1.3)

    class Squared(LinearPolicy):
        def action(self, state):
            return super().action(state) ** 2

    _rows_equal(Squared([1.0, 5.0], [1.2], [[0.3, -0.7]]), X)
    _rows_equal(FunctionPolicy(lambda x: np.array([x[0] * x[1], x[1]])), X)
    np.testing.assert_allclose(lin.action_batch(X)[:, 0],
                               np.clip(1.2 + (X - [1.0, 5.0]) @ [0.3, -0.7], 1.1, 1.3),
                               rtol=1e-15, atol=1e-15)
    with pytest.raises(ValueError, match="shape"):
        lin.action_batch([1.0, 5.0])


def test_sb3_policy_rows_do_not_depend_on_the_batch():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO, SAC

    from slip_envs.agents.rl import SB3Policy, _actor_net

    env = gym.make("slip_envs/SLIPPER-v0")
    n = env.observation_space.shape[0]
    rng = np.random.default_rng(2)
    for algo, cls in (("ppo", PPO), ("sac", SAC)):
        model = cls("MlpPolicy", env, seed=1, device="cpu")
        pol = SB3Policy(_actor_net(model, algo), algo, rng.normal(size=n),
                        rng.uniform(0.5, 2.0, n), 1e-8, 10.0, env.action_space.low,
                        env.action_space.high)
        for size in (1, 2, 7, 300):
            X = rng.normal(size=(size, n)) * 3.0
            _rows_equal(pol, X)
            # and the float64 copy is the SB3 network's function (to float32 rounding)
            import torch as th

            with th.no_grad():
                z = th.as_tensor(np.clip((X - pol._mu.numpy()) / pol._sd.numpy(), -10, 10),
                                 dtype=th.float32)
                ref = _actor_net(model, algo)(z).double().numpy()
            ref = np.tanh(ref) if algo == "sac" else np.clip(ref, -1.0, 1.0)
            lo, hi = pol.low, pol.high
            np.testing.assert_allclose(pol.action_batch(X),
                                       np.clip(lo + (hi - lo) * (ref + 1.0) / 2.0, lo, hi),
                                       rtol=1e-5, atol=1e-5 * (hi - lo).max())
    env.close()


# --- the vector env's per-sub-env levels and subsets ----------------------------------------
@pytest.mark.parametrize("env_id, keyword, levels", [
    ("slip_envs/SLIP-v0", "roughness", [0.0, 0.03, 0.06, 0.0]),
    ("slip_envs/Hopper-v0", "kick_std", [0.5, 0.0, 0.2, 1.0]),
])
def test_set_levels_gives_each_sub_env_the_single_env_of_its_level(env_id, keyword, levels):
    n = len(levels)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    venv.set_levels(keyword, levels)
    assert venv.levels(keyword).tolist() == levels
    singles = [gym.make(env_id, **{keyword: v}) for v in levels]
    obs, _ = venv.reset(seed=[5, 6, 7, 8])
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=5 + i)
        assert np.array_equal(o, obs[i])
    nominal = singles[0].unwrapped.nominal_action()
    ended = np.zeros(n, bool)
    for t in range(25):
        a = np.tile(nominal, (n, 1))
        obs, r, term, trunc, info = venv.step(a)
        for i, e in enumerate(singles):
            if ended[i]:
                continue
            o, ri, ti, tri, inf = e.step(a[i])
            assert np.array_equal(o, obs[i]) and ri == r[i] and ti == term[i], (t, i)
            assert inf["ground"] == info["ground"][i]
            if "kick" in inf:
                assert inf["kick"] == info["kick"][i]
            ended[i] = ti or tri
    assert ended.sum() < n  # most episodes ran all 25 strides
    venv.set_levels(keyword, None)
    assert venv.levels(keyword).tolist() == [0.0] * n  # the shared value again
    with pytest.raises(ValueError, match=">= 0"):
        venv.set_levels(keyword, [0.1, -0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        venv.set_levels(keyword, [0.1, 0.1])
    with pytest.raises(ValueError, match="keyword"):
        venv.set_levels("wind", levels)
    if keyword == "roughness":
        with pytest.raises(ValueError, match="no kick"):
            venv.set_levels("kick_std", [0.1] * n)


def test_subset_continues_its_sub_envs_exactly():
    env_id = "slip_envs/SLIP-v0"
    full = gym.make_vec(env_id, num_envs=6, vectorization_mode="vector_entry_point",
                        roughness=0.02)
    full.set_levels("roughness", [0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    full.reset(seed=40)
    beta = full.env.nominal_action()
    rng = np.random.default_rng(3)
    for _ in range(3):
        full.step(np.tile(beta, (6, 1)) + rng.normal(0.0, 0.01, (6, 1)))
    rows = [4, 1, 5]
    part = full.subset(rows)
    assert part.num_envs == 3 and part.levels("roughness").tolist() == [0.04, 0.01, 0.05]
    for _ in range(30):
        a = np.tile(beta, (6, 1)) + rng.normal(0.0, 0.01, (6, 1))
        o1, r1, t1, tr1, i1 = full.step(a)
        o2, r2, t2, tr2, i2 = part.step(a[rows])
        assert np.array_equal(o1[rows], o2) and np.array_equal(r1[rows], r2)
        assert np.array_equal(t1[rows], t2) and np.array_equal(tr1[rows], tr2)
        assert np.array_equal(i1["ground"][rows], i2["ground"])
    with pytest.raises(ValueError, match="distinct"):
        full.subset([1, 1])
    with pytest.raises(ValueError, match="distinct"):
        full.subset([6])
