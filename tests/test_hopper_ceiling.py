"""slip_envs.agents.hopper_ceiling: the survival dynamic programme of the impulse hopper,
checked against the env's own strides, the normal distribution's closed forms, the
optimality inequality and Monte Carlo in the env."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import norm

import slip_envs  # noqa: F401
from slip_envs.agents import hopper_ceiling as hc
from slip_envs.agents.hopper_baselines import baselines

SIGMA = 0.3  # [rad/s]


@pytest.fixture(scope="module")
def env():
    e = gym.make("slip_envs/Hopper-v0")
    yield e
    e.close()


@pytest.fixture(scope="module")
def grid(env):
    return hc.Grid.for_env(env, SIGMA, n_theta=41, n_theta_dot=61)


def test_pitch_map_is_the_envs_stride(env):
    """x' = A (x + e2 w) + B u with the env's own kick: the DP models the env exactly."""
    g = hc.Grid.for_env(env, SIGMA)
    e = gym.make("slip_envs/Hopper-v0", kick_std=SIGMA).unwrapped
    e.reset(seed=5)
    x = np.array(e.state, dtype=np.float64)
    for u in (0.1, -0.3, 0.05):
        *_, info = e.step(np.array([u]))
        assert info["kick"] != 0.0
        pred = g.A @ (x + np.array([0.0, info["kick"]])) + g.B * u
        np.testing.assert_allclose(e.state, pred, rtol=0, atol=1e-12)
        x = np.array(e.state, dtype=np.float64)


def test_one_stride_kick_integral_is_the_normal_closed_form(grid):
    """With V = 1, W(z) = P(|θ_z + A12 w| ≤ θ_limit) = Φ((L − θ)/(A12 σ)) − Φ((−L − θ)/(A12 σ)),
    on W's whole pitch axis: also for pre-kick pitches beyond the limit, which a kick can
    bring back inside it."""
    W = grid.kick_expectation(np.ones((grid.theta.size, grid.theta_dot.size)))
    t0, dt, _, _ = grid.w_axes
    theta_w = t0 + dt * np.arange(W.shape[0])
    assert theta_w[0] < -grid.limit - 0.3 and theta_w[-1] > grid.limit + 0.3
    a12, L = grid.A[0, 1], grid.limit
    inner = np.abs(grid.theta_dot) <= 3.0  # the kick's ±6σ stays on the θ̇ grid
    exact = (norm.cdf((L - theta_w) / (a12 * SIGMA))
             - norm.cdf((-L - theta_w) / (a12 * SIGMA)))
    np.testing.assert_allclose(W[:, inner], np.repeat(exact[:, None], inner.sum(), 1),
                               rtol=0, atol=1e-8)


def test_one_stride_optimum(env):
    """Over one stride the best action centres the next pitch when the box allows it
    (survival 2Φ(L/(A12 σ)) − 1), else it saturates towards it (bilinear interpolation
    of W on a 161-point pitch grid: error ≈ dθ²/8 · W'' < 1e-3)."""
    grid = hc.Grid.for_env(env, SIGMA, n_theta=161, n_theta_dot=61)
    W = hc.value_iteration(grid, horizon=1)
    a12, b1, L, u_max = grid.A[0, 1], grid.B[0], grid.limit, grid.dx_max
    best = 2 * norm.cdf(L / (a12 * SIGMA)) - 1
    x_ok = np.array([[0.05, 0.2]])  # centring needs |u| < u_max
    np.testing.assert_allclose(hc.survival_from(grid, W, x_ok), [best], atol=1e-3)
    x_far = np.array([[0.35, 1.0]])  # θ + A12 θ̇ = 0.554: u_max leaves an offset
    off = 0.35 + a12 * 1.0 + b1 * u_max
    exact = norm.cdf((L - off) / (a12 * SIGMA)) - norm.cdf((-L - off) / (a12 * SIGMA))
    np.testing.assert_allclose(hc.survival_from(grid, W, x_far), [exact], atol=1e-3)
    x_out = np.array([[0.4, 1.0]])  # even u_max leaves the pre-kick pitch beyond the limit
    off = 0.4 + a12 * 1.0 + b1 * u_max
    assert off > L
    exact = norm.cdf((L - off) / (a12 * SIGMA)) - norm.cdf((-L - off) / (a12 * SIGMA))
    assert exact > 0.4
    np.testing.assert_allclose(hc.survival_from(grid, W, x_out), [exact], atol=1e-3)


def test_the_optimum_bounds_every_baseline(env, grid):
    Wopt = hc.value_iteration(grid, horizon=40)
    X = grid.points()
    v_opt = hc.survival_from(grid, Wopt, X)
    for name, pol in baselines(env).items():
        v = hc.survival_from(grid, hc.value_iteration(grid, horizon=40, policy=pol), X,
                             policy=pol)
        assert (v <= v_opt + 1e-12).all(), name
        assert v.mean() < v_opt.mean(), name  # the saturated linear laws are not optimal


def _map_monte_carlo(g, pol, x0, n_strides, rng):
    """Survival of ``pol`` on the linear pitch map itself, all episodes at once."""
    x = x0.copy()
    alive = np.ones(len(x), dtype=bool)
    for _ in range(n_strides):
        u = np.clip(pol.action_batch(x)[:, 0], -g.dx_max, g.dx_max)
        w = rng.normal(0.0, g.sigma, len(x))
        x = x @ g.A.T + np.outer(u, g.B) + np.outer(w, g.A[:, 1])
        alive &= np.abs(x[:, 0]) <= g.limit
    return alive.mean()


def test_policy_evaluation_agrees_with_monte_carlo_of_the_map(env):
    """The grid's 200-stride survival of the deadbeat PD at 1.5× rough, averaged over the
    reset box, against 20,000 episodes of the map itself (s.e. 0.3 pts) and 600 env
    episodes (s.e. 2 pts)."""
    sigma = 0.45
    g = hc.Grid.for_env(env, sigma)
    pol = baselines(env)["deadbeat_pd"]
    grid_value = hc.survival_from(g, hc.value_iteration(g, policy=pol),
                                  hc._reset_states(env, 20), policy=pol).mean()
    rng = np.random.default_rng(1)
    x0 = rng.uniform(-0.1, 0.1, size=(20_000, 2))
    mc = _map_monte_carlo(g, pol, x0, hc.HORIZON, rng)
    assert abs(grid_value - mc) < 0.01, (grid_value, mc)
    env_mc = hc._monte_carlo(pol, sigma, 600, 0).mean()
    assert abs(grid_value - env_mc) < 0.06, (grid_value, env_mc)


def test_ceiling_policy_is_greedy_with_deadbeat_ties(env):
    """Without kicks every action that keeps the pitch within the limit survives: the
    values tie and the ceiling policy takes the deadbeat PD's action (to the action
    grid's step); with kicks it maximises the survival probability."""
    ref = baselines(env)["deadbeat_pd"]
    g0 = hc.Grid.for_env(env, 0.0, n_theta=41, n_theta_dot=61)
    pol = hc.CeilingPolicy(g0, hc.value_iteration(g0, horizon=3, ref=ref), ref)
    x = np.array([[0.0, 0.0], [0.02, -0.05], [-0.1, 0.3]])
    step = 2 * g0.dx_max / (hc.N_ACTIONS - 1)
    np.testing.assert_allclose(pol.action_batch(x), ref.action_batch(x), atol=step / 2 + 1e-12)
    assert pol(np.array([0.0, 0.0])).shape == (1,)
    g = hc.Grid.for_env(env, SIGMA, n_theta=41, n_theta_dot=61)
    W = hc.value_iteration(g, horizon=3, ref=ref)
    best = hc.survival_from(g, W, x, ref=ref)
    u = hc.CeilingPolicy(g, W, ref).action_batch(x)[:, 0]
    np.testing.assert_allclose(hc._evaluate(W, *g.w_axes, g.A, g.B, x, u), best, atol=1e-12)


def test_bad_inputs(env):
    with pytest.raises(ValueError, match="kick std"):
        hc.Grid.for_env(env, float("nan"))
    spring = gym.make("slip_envs/Hopper-v0", vertical="spring")
    with pytest.raises(ValueError, match="impulse"):
        hc.Grid.for_env(spring, SIGMA)
    assert hc.main(["--episodes", "-1"]) == 2


def test_ceiling_report_and_figure(tmp_path):
    """A coarse run end to end: every key per level, the paired differences with their
    episode counts, the ceiling above the deadbeat PD on the grid, and the PNG."""
    res = hc.ceiling(multiples=(0.0, 1.0, 1.5), mc_episodes=40, progress=False,
                     n_theta=41, n_theta_dot=61)
    assert [r["multiple"] for r in res["rows"]] == [0.0, 1.0, 1.5]
    for r in res["rows"]:
        assert r["ceiling_grid"] >= r["deadbeat_pd_grid"] - 1e-12
    assert res["rows"][0]["survival_optimal_mc"] == 1.0
    assert [p["episodes"] for p in res["paired"]["survival_optimal"]] == [30, 40]
    hc.plot_ceiling(res, tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 10_000
