"""The SB3 learners (PPO, SAC) on stride envs: the env recipe, training, the policy, loading.

**The recipe** (:func:`make_vec_env`, the same for both algorithms and for train.py):
``n_envs`` copies of the env, each ``Monitor`` → :class:`~slip_envs.agents.disturbance.DisturbanceControl`
→ gymnasium's ``RescaleAction`` to [−1, 1], in a ``DummyVecEnv`` (or ``SubprocVecEnv``),
under ``VecNormalize`` for the observations only (rewards are O(1) per stride already;
:mod:`slip_envs.agents.hyperparams`).

**Training conditions** (``condition``): ``nominal`` — the env as registered;
``disturbed`` — the env made with its rough level (``roughness`` or ``kick_std``,
:mod:`slip_envs.agents.disturbance`: the distribution the evaluation calls "rough");
``disturbed<m>x`` (e.g. ``disturbed1.5x``) — the same at m × the rough level, where the
falls that separate policies above the rough level are frequent enough to learn from;
``curriculum`` — :class:`CurriculumCallback` widens the range from which every training
episode draws its level: nominal (level 0) with probability ``CURRICULUM_NOMINAL_SHARE``,
else U(0, m(t)), m rising linearly from 0 to ``CURRICULUM_TOP`` × rough over the first
``CURRICULUM_RAMP`` of the budget (through ``VecEnv.env_method("set_disturbance_range",
0, m, share)``), so the policy ends up trained on every level from nominal to the top,
with flat ground (where holding the target pays) kept frequent. Best-model selection (``EvalCallback``) runs on the
condition's final distribution, on fixed episodes (:class:`PairedEvalCallback`).

**Layout** of a training run's directory (:func:`model_dir`:
``<out>/<Env>/<algo>/<condition>/seed<k>/``)::

    final/model.zip, final/vecnormalize.pkl, final/meta.json   the last model
    best/best_model.zip, best/vecnormalize.pkl, best/meta.json the best evaluated model
    checkpoints/<algo>_<steps>_steps.zip (+ vecnormalize)      periodic checkpoints
    monitor/<i>.monitor.csv, eval/evaluations.npz, tb/          logs (TensorBoard in tb/)

``meta.json``: env_id, algo, condition, seed, timesteps (done), requested_timesteps,
n_envs, hyperparams, env_kwargs, disturbance (keyword, rough, unit), action_low/high,
obs_shape, which (final/best), train_seconds, versions (python, slip_envs, numpy, torch,
stable_baselines3, gymnasium).

**The policy** (:class:`SB3Policy`): the trained actor as a deterministic map from *raw*
observations to *raw* actions (SI units), for evaluation and analysis like a baseline::

    z = clip((x − μ) / sqrt(σ² + ε), −c, c)          VecNormalize's statistics
    a = clip(mean_net(z), −1, 1)   (PPO)              the Gaussian's mean, SB3's clip
    a = tanh(mean_net(z))          (SAC)              the squashed Gaussian's mode
    u = clip(low + (high − low)(a + 1)/2, low, high)  RescaleAction, then the env's clip

computed in float64 on a float64 copy of the actor network whose linear layers multiply
row by row (:class:`RowLinear`) on one torch thread, so that an observation's action is
the same bits whether it is computed alone or in a batch (the batched evaluation relies on
it); ``jacobian(x)`` = ∂u/∂x by torch autograd through those stages (zero where a clip is
active).

:func:`load_policy` loads any model saved here or by rl-zoo3 (``logs/<algo>/<env>_<n>/``
with ``<env>.zip``/``best_model.zip`` and ``<env>/vecnormalize.pkl``, ``args.yml``,
``config.yml``) and refuses one recorded for another env id.
"""
from __future__ import annotations

import contextlib
import copy
import importlib
import json
import math
import os
import pickle
import platform
import re
import sys
import time
import zipfile
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Iterator

import gymnasium as gym
import numpy as np

from slip_envs._extras import require

#: OpenMP's wait policy in a process that trains or runs torch models, unless
#: OMP_WAIT_POLICY is set: by default an OpenMP thread that finishes a parallel region
#: spins a while before it sleeps, and numba's parallel kernels (the SLIP baselines'
#: scans, the native vector env's batches) run on torch's OpenMP runtime once torch is
#: loaded; on a small machine the spinning takes the cores torch's updates need.
#: Measured on the 2-core machine, PPO on SLIP (4 native copies, torch on one thread):
#: 316 env steps/s of CPU time with the default policy, 1998 with "PASSIVE" (idle
#: threads sleep at once), 1895 with numba's "workqueue" layer instead of OpenMP, which
#: is no alternative: it aborts the process when two threads launch parallel kernels at
#: once (a Dask cluster of thread workers, a thread pool running sweeps).
OMP_WAIT_POLICY = "PASSIVE"


def _omp_wait_policy() -> None:
    """Set ``OMP_WAIT_POLICY`` if the user set none and torch is not loaded yet (an
    OpenMP runtime reads it when it loads; later it has no effect)."""
    if "OMP_WAIT_POLICY" not in os.environ and "torch" not in sys.modules:
        os.environ["OMP_WAIT_POLICY"] = OMP_WAIT_POLICY


_omp_wait_policy()
require("train", "torch", "stable_baselines3", what="slip_envs.agents.rl")
import torch as th  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.base_class import BaseAlgorithm  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env as _sb3_make_vec_env  # noqa: E402
from stable_baselines3.common.logger import HumanOutputFormat, Logger  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecEnvWrapper,
    VecMonitor,
    VecNormalize,
)

from slip_envs.agents.disturbance import (  # noqa: E402
    CONDITIONS as _CONDITIONS,
    DisturbanceControl,
    condition_multiple,
    disturbance,
)
from slip_envs.agents.hyperparams import HYPERPARAMS  # noqa: E402
from slip_envs.agents.policy import Policy, as_batch  # noqa: E402

#: the learners: name -> SB3 class
ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
#: training conditions (module docstring), besides disturbed<m>x
CONDITIONS = _CONDITIONS
#: keys of a hyperparameter entry that rl-zoo3 consumes itself (not algorithm arguments)
ZOO_KEYS = ("n_timesteps", "n_envs", "normalize", "env_wrapper", "policy")
#: evaluations by the EvalCallback over one training run
N_EVALUATIONS = 8
#: checkpoints over one training run
N_CHECKPOINTS = 4
#: episodes per EvalCallback evaluation (best-model selection)
EVAL_CALLBACK_EPISODES = 10
#: seed offset of the EvalCallback's episodes, so that best-model selection never sees the
#: episodes of the final evaluation (slip_envs.agents.evaluate uses eval_seed + i, i < 10^4)
EVAL_SEED_OFFSET = 100_000
#: curriculum: top of the level range, as a multiple of the rough level [dimensionless]
CURRICULUM_TOP = 2.0
#: curriculum: fraction of the budget over which the range widens to the top [dimensionless]
CURRICULUM_RAMP = 0.5
#: curriculum: share of the episodes on flat ground (level 0) [dimensionless]
CURRICULUM_NOMINAL_SHARE = 0.5
#: curriculum: the range is pushed to the envs when it has grown by this fraction of the top
CURRICULUM_UPDATE = 0.01
MODEL_FILE = "model.zip"
BEST_MODEL_FILE = "best_model.zip"
VECNORM_FILE = "vecnormalize.pkl"
META_FILE = "meta.json"
#: VecMonitor's file of a native vector env (one file for all copies; SB3 appends
#: ".monitor.csv")
NATIVE_MONITOR = "native"
#: the vectorizations of the training envs (make_vec_env)
VEC_ENVS = ("dummy", "subproc", "native")


# --- hyperparameters in rl-zoo3's format ---------------------------------------------------
def get_hyperparams(env_id: str, algo: str = "ppo") -> dict[str, Any]:
    """A deep copy of the rl-zoo3-format hyperparameters of ``env_id`` for ``algo``."""
    if algo not in HYPERPARAMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(HYPERPARAMS)}")
    if env_id not in HYPERPARAMS[algo]:
        raise ValueError(f"no {algo.upper()} hyperparameters for env id {env_id!r}; "
                         f"known: {sorted(HYPERPARAMS[algo])}")
    return copy.deepcopy(HYPERPARAMS[algo][env_id])


def wrapper_specs(spec: Any) -> list[tuple[str, dict[str, Any]]]:
    """rl-zoo3 ``env_wrapper`` value (str, {name: kwargs}, or a list of those) as pairs."""
    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for it in items:
        if isinstance(it, str):
            out.append((it, {}))
        elif isinstance(it, dict) and len(it) == 1:
            (name, kw), = it.items()
            out.append((name, dict(kw or {})))
        else:
            raise ValueError(f"bad env_wrapper entry {it!r}")
    return out


def normalize_kwargs(spec: Any) -> dict[str, Any] | None:
    """rl-zoo3 ``normalize`` value (bool, dict, or a "dict(...)" string) as VecNormalize
    keywords; None for no normalization."""
    if spec is None or spec is False:
        return None
    if spec is True:
        return {}
    if isinstance(spec, dict):
        return dict(spec)
    if isinstance(spec, str):
        m = re.fullmatch(r"\s*dict\((.*)\)\s*", spec, flags=re.S)
        if m is None:
            raise ValueError(f"bad normalize entry {spec!r}: expected 'dict(key=value, ...)'")
        out: dict[str, Any] = {}
        for part in filter(None, (p.strip() for p in m.group(1).split(","))):
            key, _, value = part.partition("=")
            out[key.strip()] = json.loads(value.strip().replace("True", "true")
                                          .replace("False", "false"))
        return out
    raise ValueError(f"bad normalize entry {spec!r}")


# --- the env recipe ----------------------------------------------------------------------------
def _make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """Env factory that works in fresh (spawned) processes too."""
    import slip_envs  # noqa: F401  (registers the ids)

    return gym.make(env_id, **kwargs)


def _rescale_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """RescaleAction's bounds as float32 (no precision warning from Box)."""
    return {k: np.float32(v) if isinstance(v, (int, float)) else v for k, v in kwargs.items()}


def _wrap(env: gym.Env, specs: list[tuple[str, dict[str, Any]]], keyword: str | None) -> gym.Env:
    """DisturbanceControl (if ``keyword``), then rl-zoo3-style wrapper specs in order."""
    if keyword is not None:
        env = DisturbanceControl(env, keyword)
    for name, kwargs in specs:
        mod, cls = name.rsplit(".", 1)
        wrapper = getattr(importlib.import_module(mod), cls)
        kw = _rescale_kwargs(kwargs) if cls == "RescaleAction" else dict(kwargs)
        env = wrapper(env, **kw)
    return env


def _native_rescale(specs: list[tuple[str, dict[str, Any]]]) -> tuple[Any, Any] | None:
    """The (min_action, max_action) of the wrapper specs for :class:`NativeVecEnv`, which
    applies RescaleAction to the whole batch; any other wrapper has no batched form."""
    bounds = None
    for name, kwargs in specs:
        if name.rsplit(".", 1)[-1] != "RescaleAction" or bounds is not None:
            raise ValueError(f"vec_env='native' applies one RescaleAction to the batch; the "
                             f"env_wrapper {name!r} has no batched form: use vec_env='dummy'")
        kw = _rescale_kwargs(kwargs)
        bounds = (kw["min_action"], kw["max_action"])
    return bounds


def _native_vec_env(env_id: str, n_envs: int, seed: int, specs: list[tuple[str, dict[str, Any]]],
                    kwargs: dict[str, Any], monitor_dir: str | None) -> VecEnv:
    """The native recipe: NativeVecEnv (RescaleAction and DisturbanceControl applied to the
    batch) under VecMonitor (``<monitor_dir>/native.monitor.csv``)."""
    from slip_envs.agents.sb3_vector import NativeVecEnv

    venv = NativeVecEnv(env_id, n_envs, rescale_action=_native_rescale(specs),
                        disturbance=disturbance(env_id).keyword, **kwargs)
    venv.seed(seed)
    filename = None
    if monitor_dir is not None:
        os.makedirs(monitor_dir, exist_ok=True)
        filename = os.path.join(monitor_dir, NATIVE_MONITOR)
    return VecMonitor(venv, filename=filename)


def condition_kwargs(env_id: str, condition: str) -> dict[str, float]:
    """The env keywords of a training condition: {} (nominal, curriculum) or the level
    of :func:`condition_multiple` × the rough level (disturbed, disturbed<m>x)."""
    m = condition_multiple(condition)
    d = disturbance(env_id)
    return {d.keyword: m * d.rough} if m else {}


def make_vec_env(env_id: str, n_envs: int = 1, seed: int = 0, *, algo: str = "ppo",
                 condition: str = "nominal", env_kwargs: dict[str, Any] | None = None,
                 monitor_dir: str | None = None, vec_env: str = "dummy",
                 normalize: bool = True, training: bool = True) -> VecEnv:
    """The wrapped, normalized VecEnv that train.py trains on (module docstring).

    Args:
        env_id: a registered slip_envs id.
        n_envs: env copies; seed: copy i resets first with seed + i.
        algo: whose hyperparameters give the wrappers and the normalization ("ppo"/"sac").
        condition: "nominal", "disturbed" (the rough level), "disturbed<m>x" (m × the rough
            level) or "curriculum" (nominal until a :class:`CurriculumCallback` widens the
            level range).
        env_kwargs: further ``gym.make`` keywords (they win over the condition's).
        monitor_dir: where Monitor writes ``<i>.monitor.csv`` (native: VecMonitor writes
            ``native.monitor.csv``; None: no files).
        vec_env: "dummy" (copies stepped in turn in one process), "subproc" (one process
            per copy) or "native" (:class:`~slip_envs.agents.sb3_vector.NativeVecEnv`: all
            copies' strides in one batched call; RescaleAction and DisturbanceControl
            applied to the batch with the same numbers, VecMonitor for the episodes).
        normalize: wrap in VecNormalize as the hyperparameters say (False: never).
        training: VecNormalize updates its statistics (False for evaluation envs).
    """
    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    if not (isinstance(n_envs, int) and n_envs >= 1):
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    hp = get_hyperparams(env_id, algo)
    kwargs = {**condition_kwargs(env_id, condition), **(env_kwargs or {})}
    specs = wrapper_specs(hp.get("env_wrapper"))
    if vec_env == "native":
        venv = _native_vec_env(env_id, n_envs, seed, specs, kwargs, monitor_dir)
    else:
        cls = SubprocVecEnv if vec_env == "subproc" and n_envs > 1 else DummyVecEnv
        venv = _sb3_make_vec_env(partial(_make_env, env_id), n_envs=n_envs, seed=seed,
                                 env_kwargs=kwargs, monitor_dir=monitor_dir,
                                 wrapper_class=partial(_wrap, specs=specs,
                                                       keyword=disturbance(env_id).keyword),
                                 vec_env_cls=cls)
    norm_kw = normalize_kwargs(hp.get("normalize")) if normalize else None
    if norm_kw is not None:
        norm_kw.setdefault("gamma", hp.get("gamma", 0.99))
        if not training:
            norm_kw.update(training=False, norm_reward=False)
        venv = VecNormalize(venv, **norm_kw)
    return venv


class SeedCycle(gym.Wrapper):
    """Reset with seeds[0], seeds[1], … in turn (ignoring the seed passed to reset);
    ``restart_seeds()`` starts the cycle over. Lets every evaluation of the
    :class:`PairedEvalCallback` see the same episodes."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        self.seeds = [int(s) for s in seeds]
        self._k = 0

    def restart_seeds(self) -> None:
        self._k = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        s = self.seeds[self._k % len(self.seeds)]
        self._k += 1
        return self.env.reset(seed=s, options=options)


class PairedEvalCallback(EvalCallback):
    """EvalCallback whose evaluations all run the same episodes (the eval env is a
    :class:`SeedCycle`), so that choosing the best model compares checkpoints on equal
    terms instead of on different random starts."""

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.env_method("restart_seeds")
        return super()._on_step()


def make_eval_vec(env_id: str, seeds: list[int], *, algo: str = "ppo",
                  condition: str = "nominal", env_kwargs: dict[str, Any] | None = None,
                  vec_env: str = "dummy") -> VecEnv:
    """One env of the recipe (no VecNormalize) that resets through ``seeds`` in turn; for
    the curriculum its level is drawn from the curriculum's final range.

    ``vec_env``: the training envs' vectorization; for "native" (whose VecMonitor is a
    wrapper layer the DummyVecEnv's Monitors are not) the env gets a
    :class:`MirrorLayer` so that SB3's ``sync_envs_normalization``, which walks the
    training and evaluation wrapper chains in step, finds VecNormalize at the same depth.
    The episodes and their returns are the same for every vectorization."""
    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    hp = get_hyperparams(env_id, algo)
    d = disturbance(env_id)
    kwargs = {**condition_kwargs(env_id, condition), **(env_kwargs or {})}

    def fn() -> gym.Env:
        env = _wrap(Monitor(_make_env(env_id, **kwargs)), wrapper_specs(hp.get("env_wrapper")),
                    d.keyword)
        if condition == "curriculum":
            env.get_wrapper_attr("set_disturbance_range")(0.0, CURRICULUM_TOP * d.rough,
                                                          CURRICULUM_NOMINAL_SHARE)
        return SeedCycle(env, seeds)

    venv = DummyVecEnv([fn])
    return MirrorLayer(venv) if vec_env == "native" else venv


class MirrorLayer(VecEnvWrapper):
    """A VecEnv wrapper that changes nothing: it stands in the evaluation env's chain
    where the native training env has its VecMonitor (:func:`make_eval_vec`)."""

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        return self.venv.step_wait()


class SaveVecNormalizeCallback(BaseCallback):
    """On a new best model (EvalCallback's ``callback_on_new_best``), save the
    VecNormalize statistics next to it, so the best model loads with the statistics
    it was evaluated with (as rl-zoo3 does)."""

    def __init__(self, save_dir: str) -> None:
        super().__init__()
        self.save_dir = save_dir

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            os.makedirs(self.save_dir, exist_ok=True)
            vn.save(os.path.join(self.save_dir, VECNORM_FILE))
        return True


class CurriculumCallback(BaseCallback):
    """Widen the training envs' disturbance range: every episode is nominal with
    probability ``nominal_share``, else draws its level from U(0, m(t)),
    m(t) = top · min(1, t / (ramp · total)) [the disturbance's unit], t the
    timesteps so far (module docstring). Pushed through ``env_method`` whenever m has
    grown by ``CURRICULUM_UPDATE`` of the top; ``level`` is the current m."""

    def __init__(self, top: float, total: int, ramp: float = CURRICULUM_RAMP,
                 nominal_share: float = CURRICULUM_NOMINAL_SHARE) -> None:
        super().__init__()
        self.nominal_share = float(nominal_share)
        if not (math.isfinite(top) and top >= 0.0):
            raise ValueError(f"top must be finite and >= 0, got {top!r}")
        if not (0.0 < ramp <= 1.0) or total < 1:
            raise ValueError(f"need 0 < ramp <= 1 and total >= 1, got {ramp!r}, {total!r}")
        self.top, self.total, self.ramp = float(top), int(total), float(ramp)
        self.level = -1.0

    def target(self, t: int) -> float:
        return self.top * min(1.0, t / (self.ramp * self.total))

    def _push(self) -> None:
        m = self.target(self.num_timesteps)
        if m - self.level >= CURRICULUM_UPDATE * self.top or (m == self.top != self.level):
            self.training_env.env_method("set_disturbance_range", 0.0, m, self.nominal_share)
            self.level = m
            self.logger.record("curriculum/level_max", m)

    def _on_training_start(self) -> None:
        self._push()

    def _on_step(self) -> bool:
        self._push()
        return True


# --- the deterministic policy -----------------------------------------------------------------
def _actor_net(model: BaseAlgorithm, algo: str) -> th.nn.Module:
    """The network from normalized observations to the pre-squash action mean."""
    if algo == "ppo":
        pol = model.policy
        return th.nn.Sequential(pol.pi_features_extractor, pol.mlp_extractor.policy_net,
                                pol.action_net)
    if algo == "sac":
        actor = model.actor
        if actor.use_sde:
            raise ValueError("SAC with gSDE is not supported (its mean is clipped, not squashed)")
        return th.nn.Sequential(actor.features_extractor, actor.latent_pi, actor.mu)
    raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(ALGOS)}")


class RowLinear(th.nn.Module):
    """``nn.Linear`` computed as a batch of 1-row matrix products (``torch.bmm``): each
    row's result is the same bits whatever the batch size (a plain ``Linear`` goes
    through one matrix product whose blocking, hence rounding, depends on the batch:
    measured differences of 1-2 ulp between a row alone and in a batch)."""

    def __init__(self, linear: th.nn.Linear) -> None:
        super().__init__()
        self.register_buffer("weight_t", linear.weight.detach().t().contiguous())
        bias = linear.bias
        self.register_buffer("bias", None if bias is None else bias.detach().clone())

    def forward(self, x: th.Tensor) -> th.Tensor:
        w = self.weight_t.unsqueeze(0).expand(x.shape[0], -1, -1)
        y = th.bmm(x.unsqueeze(1), w).squeeze(1)
        return y if self.bias is None else y + self.bias


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Torch's intra-op threads at 1 for the block (then restored): with more, a matrix
    product may split its sums across threads, and a row's rounding then depends on the
    batch it is in (measured on 256-unit layers with 2 threads)."""
    n = th.get_num_threads()
    if n == 1:
        yield
        return
    th.set_num_threads(1)
    try:
        yield
    finally:
        th.set_num_threads(n)


def _row_wise(module: th.nn.Module) -> th.nn.Module:
    """``module`` with every ``nn.Linear`` replaced by its :class:`RowLinear` (in place)."""
    for name, child in module.named_children():
        if isinstance(child, th.nn.Linear):
            setattr(module, name, RowLinear(child))
        else:
            _row_wise(child)
    return module


class SB3Policy(Policy):
    """A trained SB3 actor (PPO or SAC) as a deterministic raw-observation → raw-action map.

    See the module docstring for the stages. ``__call__``/``predict`` and ``jacobian``
    share one float64 forward pass (:meth:`forward`).

    Args:
        actor: torch module mapping normalized observations (batch × n_obs) to the action
            mean in [-1, 1] units before PPO's clip / SAC's tanh (copied to float64 here).
        algo: "ppo" (clip) or "sac" (tanh).
        obs_mean, obs_var: VecNormalize's running mean and variance (None: no
            normalization). epsilon, clip_obs: VecNormalize's ε and c.
        action_low, action_high: the raw env's action box.
        meta: facts saved with the model (env id, algorithm, condition, seed, ...).
    """

    def __init__(self, actor: th.nn.Module, algo: str, obs_mean: np.ndarray | None,
                 obs_var: np.ndarray | None, epsilon: float, clip_obs: float,
                 action_low: np.ndarray, action_high: np.ndarray, name: str | None = None,
                 meta: dict[str, Any] | None = None, sb3_model: BaseAlgorithm | None = None,
                 vec_normalize: VecNormalize | None = None) -> None:
        if algo not in ALGOS:
            raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(ALGOS)}")
        self.algo = algo
        self.actor = _row_wise(copy.deepcopy(actor).to("cpu").double().eval())
        for p in self.actor.parameters():
            p.requires_grad_(False)
        self.normalize = obs_mean is not None
        self._mu = th.as_tensor(np.zeros(1) if obs_mean is None else np.asarray(obs_mean, np.float64))
        self._sd = th.as_tensor(np.ones(1) if obs_var is None
                                else np.sqrt(np.asarray(obs_var, np.float64) + float(epsilon)))
        self.epsilon, self.clip_obs = float(epsilon), float(clip_obs)
        self.low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        self._lo, self._hi = th.as_tensor(self.low), th.as_tensor(self.high)
        self.name = name or algo
        self.meta = dict(meta or {})
        self.sb3_model = sb3_model
        self.vec_normalize = vec_normalize

    @property
    def env_id(self) -> str | None:
        return self.meta.get("env_id")

    def forward(self, x: th.Tensor) -> th.Tensor:
        """u(x) for a float64 tensor x (n_obs,) or (batch, n_obs); differentiable."""
        single = x.dim() == 1
        z = x.reshape(1, -1) if single else x
        if self.normalize:
            z = th.clamp((z - self._mu) / self._sd, -self.clip_obs, self.clip_obs)
        m = self.actor(z)
        a = th.tanh(m) if self.algo == "sac" else th.clamp(m, -1.0, 1.0)
        u = self._lo + (self._hi - self._lo) * (a + 1.0) * 0.5
        u = th.minimum(th.maximum(u, self._lo), self._hi)
        return u[0] if single else u

    def action(self, state: np.ndarray) -> np.ndarray:
        with th.no_grad(), _one_thread():
            return self.forward(th.as_tensor(np.asarray(state, dtype=np.float64))).numpy()

    def action_batch(self, states: np.ndarray) -> np.ndarray:
        """Actions (N, n_action) for states (N, n_obs) in one forward pass; row i is
        ``self(states[i])`` bit for bit (:class:`RowLinear`)."""
        with th.no_grad(), _one_thread():
            return self.forward(th.as_tensor(as_batch(states))).numpy()

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style: one observation or a batch (n × n_obs) → float32 actions. Only the
        deterministic action exists here (``deterministic=False`` is a ValueError)."""
        if not deterministic:
            raise ValueError("SB3Policy is the deterministic policy; use the SB3 model "
                             "(.sb3_model) to sample stochastic actions")
        with th.no_grad(), _one_thread():
            u = self.forward(th.as_tensor(np.asarray(obs, dtype=np.float64))).numpy()
        return u.astype(np.float32), None

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        """∂u/∂x (n_action × n_obs) by autograd through normalization, network, squash,
        rescale, in float64."""
        x = th.as_tensor(np.asarray(state, dtype=np.float64).reshape(-1))
        with _one_thread():
            J = th.autograd.functional.jacobian(self.forward, x)
        return J.detach().numpy().reshape(self.low.size, x.numel())

    @classmethod
    def from_sb3(cls, model: BaseAlgorithm, vec_normalize: VecNormalize | None,
                 action_low: Any, action_high: Any, algo: str, name: str | None = None,
                 meta: dict[str, Any] | None = None) -> "SB3Policy":
        """Wrap an SB3 PPO/SAC model (MlpPolicy) and its VecNormalize statistics."""
        if vec_normalize is not None and vec_normalize.norm_obs:
            mean, var = vec_normalize.obs_rms.mean, vec_normalize.obs_rms.var
            eps, clip = vec_normalize.epsilon, vec_normalize.clip_obs
        else:
            mean = var = None
            eps, clip = 0.0, math.inf
        return cls(_actor_net(model, algo), algo, mean, var, eps, clip, action_low,
                   action_high, name=name, meta=meta, sb3_model=model,
                   vec_normalize=vec_normalize)

    def save(self, directory: str | os.PathLike) -> Path:
        """Write model.zip, vecnormalize.pkl and meta.json into ``directory``."""
        if self.sb3_model is None:
            raise ValueError("this SB3Policy has no SB3 model to save")
        return save_model(self.sb3_model, self.vec_normalize, directory,
                          {**self.meta, "action_low": self.low.tolist(),
                           "action_high": self.high.tolist()})


def versions() -> dict[str, str]:
    """Library versions recorded in meta.json."""
    import stable_baselines3

    import slip_envs

    return {"python": platform.python_version(), "slip_envs": slip_envs.__version__,
            "numpy": np.__version__, "torch": th.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gym.__version__}


def save_model(model: BaseAlgorithm, vec_normalize: VecNormalize | None,
               directory: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """Save an SB3 model with its normalization statistics and facts (meta.json)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    model.save(d / MODEL_FILE)
    if vec_normalize is not None:
        # statistics unpickled without a venv (load_policy) lack what VecNormalize's
        # __getstate__ deletes; restore empty stand-ins so they can be saved again
        for attr, default in (("venv", None), ("class_attributes", {}), ("returns", None)):
            if attr not in vars(vec_normalize):
                setattr(vec_normalize, attr, default)
        vec_normalize.save(str(d / VECNORM_FILE))
    (d / META_FILE).write_text(json.dumps(_jsonable(meta), indent=2, sort_keys=True))
    return d


# --- loading ------------------------------------------------------------------------------------
class EnvMismatch(ValueError):
    """A model recorded for one env id was asked to run on another (``recorded``: the
    model's env id, ``requested``: the one asked for)."""

    def __init__(self, message: str, recorded: str, requested: str) -> None:
        super().__init__(message)
        self.recorded, self.requested = recorded, requested


def _zoo_value(path: Path, key: str) -> str | None:
    """``key``'s value in an rl-zoo3 args.yml/config.yml (PyYAML if installed, else the
    OrderedDict pair layout rl-zoo3 writes: ``- - key`` then ``  - value``)."""
    text = path.read_text()
    try:
        import yaml  # optional

        data = yaml.load(text, Loader=getattr(yaml, "UnsafeLoader", yaml.SafeLoader))
        if isinstance(data, dict) and key in data:
            return str(data[key])
    except Exception:  # not installed, or a layout PyYAML cannot read: use the pattern
        pass
    m = re.search(rf"^\s*(?:-\s+)+{re.escape(key)}\s*\n\s*-\s+(.+?)\s*$", text, flags=re.M)
    if m is None:
        m = re.search(rf"^\s*{re.escape(key)}\s*:\s*(.+?)\s*$", text, flags=re.M)
    return None if m is None else m.group(1).strip().strip("'\"")


@dataclass
class _Found:
    zip: Path
    vecnormalize: Path | None
    meta: dict[str, Any]
    source: str  # "slip_envs", "rl-zoo3" or "bare"


def _locate(path: Path) -> _Found:
    """The model zip, its statistics and its recorded facts under ``path``: a training
    directory (``seed<k>/``: best/ if present, else final/), a final/ or best/ directory,
    an rl-zoo3 run folder, or a zip."""
    if path.is_dir():
        for sub in ("best", "final"):
            if (path / sub / META_FILE).is_file() and any(
                    (path / sub / f).is_file() for f in (MODEL_FILE, BEST_MODEL_FILE)):
                return _locate(path / sub)
        zips = [path / MODEL_FILE, path / BEST_MODEL_FILE]
        zips += sorted(p for p in path.glob("*.zip") if not p.name.endswith("_steps.zip"))
        z = next((p for p in zips if p.is_file()), None)
        if z is None:
            raise FileNotFoundError(f"no model zip ({MODEL_FILE}, {BEST_MODEL_FILE} or "
                                    f"rl-zoo3's <env>.zip) in {path}")
    elif path.is_file():
        z = path
    elif path.with_suffix(".zip").is_file():
        z = path.with_suffix(".zip")
    else:
        raise FileNotFoundError(f"no model at {path}")
    d = z.parent
    if (d / META_FILE).is_file():
        meta = json.loads((d / META_FILE).read_text())
        vn = d / VECNORM_FILE
        return _Found(z, vn if vn.is_file() else None, meta, "slip_envs")
    # rl-zoo3: <run>/<env>.zip or best_model.zip, with <run>/<env>/{args,config}.yml and
    # vecnormalize.pkl in the one subfolder that has them
    subs = sorted(p.parent for p in d.glob(f"*/args.yml"))
    if subs:
        sub = subs[0]
        meta = {}
        env_id = _zoo_value(sub / "args.yml", "env")
        algo = _zoo_value(sub / "args.yml", "algo")
        if env_id is not None:
            meta["env_id"] = env_id
        if algo is not None:
            meta["algo"] = algo.lower()
        vn = sub / VECNORM_FILE
        return _Found(z, vn if vn.is_file() else None, meta, "rl-zoo3")
    vn = d / VECNORM_FILE
    return _Found(z, vn if vn.is_file() else None, {}, "bare")


def _algo_of_zip(z: Path) -> str:
    """The algorithm of an SB3 zip, from the module of its saved policy class."""
    with zipfile.ZipFile(z) as f:
        data = json.loads(f.read("data").decode())
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in ALGOS:
        if f".{name}." in module:
            return name
    raise ValueError(f"{z}: cannot tell its algorithm from its policy class {module!r}; "
                     f"supported: {sorted(ALGOS)}")


def load_policy(path: str | os.PathLike, env_id: str | None = None,
                name: str | None = None) -> SB3Policy:
    """Load a PPO or SAC policy saved by train.py or by rl-zoo3, with its statistics.

    Args:
        path: a training directory (``<out>/<Env>/<algo>/<condition>/seed<k>/``: its best
            model if there is one, else the final), a ``final/`` or ``best/`` directory, an
            rl-zoo3 run folder (``logs/<algo>/<env>_<n>/``), or a model zip.
        env_id: the env the policy is meant for. If the model records an env id, a
            different one raises :class:`EnvMismatch` (a ValueError) naming both; a model
            without a record needs ``env_id``, and its observation and action shapes must
            match that env's.
        name: the policy's label (default: ``<algo>_<condition>`` or the algorithm).

    Returns:
        An :class:`SB3Policy`: callable obs → action on the env's own (unscaled) action
        space, with ``jacobian`` and ``predict(obs, deterministic=True)``.
    """
    found = _locate(Path(path))
    meta = dict(found.meta)
    recorded = meta.get("env_id")
    if recorded is not None and env_id is not None and recorded != env_id:
        raise EnvMismatch(f"{found.zip} was trained on {recorded!r}, not {env_id!r}",
                          recorded, env_id)
    env_id = recorded or env_id
    if env_id is None:
        raise ValueError(f"{found.zip}: no env id recorded beside the model (no meta.json "
                         f"or rl-zoo3 args.yml); give the env id")
    algo = meta.get("algo") or _algo_of_zip(found.zip)
    if algo not in ALGOS:
        raise ValueError(f"{found.zip}: unsupported algorithm {algo!r}; supported: {sorted(ALGOS)}")
    env = _make_env(env_id)
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    low = np.asarray(meta.get("action_low", env.action_space.low), np.float64)
    high = np.asarray(meta.get("action_high", env.action_space.high), np.float64)
    env.close()
    model = ALGOS[algo].load(str(found.zip), device="cpu")
    if model.observation_space.shape != obs_shape or model.action_space.shape != act_shape:
        raise EnvMismatch(f"{found.zip} has observations {model.observation_space.shape} and "
                          f"actions {model.action_space.shape}; {env_id} has {obs_shape} and "
                          f"{act_shape}: it was not trained on {env_id!r}", "another env",
                          env_id)
    vn = None
    if found.vecnormalize is not None:
        with open(found.vecnormalize, "rb") as f:
            vn = pickle.load(f)
    meta.update(env_id=env_id, algo=algo, source=found.source, path=str(found.zip))
    label = name or (f"{algo}_{meta['condition']}" if meta.get("condition") else algo)
    return SB3Policy.from_sb3(model, vn, low, high, algo, name=label, meta=meta)


# --- training -------------------------------------------------------------------------------------
def model_dir(out: str | os.PathLike, env_id: str, algo: str, condition: str, seed: int) -> Path:
    """``<out>/<Env>/<algo>/<condition>/seed<k>/``: where a training run keeps its files."""
    return Path(out) / env_id.split("/")[-1] / algo / condition / f"seed{int(seed)}"


@dataclass
class TrainResult:
    """What :func:`train` produced."""

    policy: SB3Policy  # the best evaluated model if there was an evaluation, else the last
    final_policy: SB3Policy
    env_id: str
    algo: str
    condition: str
    seed: int
    timesteps: int
    seconds: float
    out_dir: Path
    used_best: bool
    resumed: bool = False
    hyperparams: dict[str, Any] = field(default_factory=dict)

    @property
    def steps_per_second(self) -> float:
        return self.timesteps / self.seconds if self.seconds > 0 else float("nan")


def _budget(hp: dict[str, Any], algo: str, total: int, n: int) -> None:
    """Shrink PPO's rollout (one rollout, one minibatch) and SAC's warm-up to tiny budgets."""
    if algo == "ppo":
        n_steps = max(2, min(int(hp.get("n_steps", 2048)), -(-total // n)))
        if n_steps < int(hp.get("n_steps", 2048)):
            hp["batch_size"] = n_steps * n
        hp["n_steps"] = n_steps
    else:
        hp["learning_starts"] = min(int(hp.get("learning_starts", 100)), max(total // 4, 1))


def _resumable(d: Path, wanted: dict[str, Any]) -> bool:
    m = d / "final" / META_FILE
    if not (m.is_file() and (d / "final" / MODEL_FILE).is_file()):
        return False
    meta = json.loads(m.read_text())
    return all(meta.get(k) == v for k, v in _jsonable(wanted).items())


def train(env_id: str, algo: str, out_dir: str | os.PathLike, *, condition: str = "nominal",
          timesteps: int | None = None, seed: int = 0, n_envs: int | None = None,
          vec_env: str = "dummy", env_kwargs: dict[str, Any] | None = None,
          progress_bar: bool = True, eval_episodes: int = EVAL_CALLBACK_EPISODES,
          n_evaluations: int = N_EVALUATIONS, n_checkpoints: int = N_CHECKPOINTS,
          verbose: int = 0, tensorboard: bool = True, torch_threads: int | None = 1,
          overrides: dict[str, Any] | None = None, resume: bool = False) -> TrainResult:
    """Train ``algo`` ("ppo" or "sac") on ``env_id`` under a training ``condition``.

    Args:
        out_dir: this run's directory (module docstring; :func:`model_dir` gives the
            standard place).
        condition: "nominal", "disturbed", "disturbed<m>x" or "curriculum" (module
            docstring).
        timesteps: total env steps (strides); default the entry's ``n_timesteps``.
        seed: seeds the algorithm, the training envs (seed + i) and the eval episodes.
        n_envs: parallel env copies; default the entry's ``n_envs``.
        vec_env: "dummy" or "subproc" (worth it only for envs much slower than the update).
        env_kwargs: keyword overrides for ``gym.make`` (training and evaluation).
        eval_episodes, n_evaluations: EvalCallback episodes per evaluation and number of
            evaluations (0 disables); n_checkpoints: number of checkpoints (0 disables).
        torch_threads: torch intra-op threads (1 is fastest for these small nets on a
            shared machine; None leaves torch's default).
        overrides: hyperparameter overrides (rl-zoo3 keys or algorithm arguments).
        resume: if ``out_dir`` holds a finished run with the same env, algorithm,
            condition, seed, budget and hyperparameters, load it instead of training.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {sorted(ALGOS)}")
    kw_cond = condition_kwargs(env_id, condition)
    hp = get_hyperparams(env_id, algo)
    hp.update(overrides or {})
    saved_hp = copy.deepcopy(hp)
    total = int(timesteps if timesteps is not None else hp["n_timesteps"])
    n = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    if total < 1 or n < 1:
        raise ValueError(f"timesteps and n_envs must be >= 1, got {total} and {n}")
    out = Path(out_dir)
    wanted = {"env_id": env_id, "algo": algo, "condition": condition, "seed": int(seed),
              "requested_timesteps": total, "n_envs": n, "hyperparams": saved_hp,
              "env_kwargs": env_kwargs or {}}
    if resume and _resumable(out, wanted):
        return _reload(out, env_id, algo, condition, seed, saved_hp)

    for k in ZOO_KEYS:
        hp.pop(k, None)
    _budget(hp, algo, total, n)
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))
    dirs = {k: out / k for k in ("final", "best", "checkpoints", "monitor", "eval", "tb")}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    for stale in (dirs["best"] / BEST_MODEL_FILE, dirs["best"] / VECNORM_FILE):
        stale.unlink(missing_ok=True)  # a re-run must not keep an older run's best model
    venv = make_vec_env(env_id, n, seed, algo=algo, condition=condition, env_kwargs=env_kwargs,
                        monitor_dir=str(dirs["monitor"]), vec_env=vec_env)
    eval_seeds = [seed + EVAL_SEED_OFFSET + i for i in range(max(eval_episodes, 1))]
    eval_venv = make_eval_vec(env_id, eval_seeds, algo=algo, condition=condition,
                              env_kwargs=env_kwargs, vec_env=vec_env)
    norm_kw = normalize_kwargs(saved_hp.get("normalize"))
    if norm_kw is not None:
        eval_venv = VecNormalize(eval_venv, **{**norm_kw, "training": False, "norm_reward": False})
    raw = _make_env(env_id, **{**kw_cond, **(env_kwargs or {})})
    low, high = raw.action_space.low, raw.action_space.high
    obs_shape = raw.observation_space.shape
    raw.close()

    callbacks: list[BaseCallback] = []
    d = disturbance(env_id)
    if condition == "curriculum":
        callbacks.append(CurriculumCallback(CURRICULUM_TOP * d.rough, total))
    if n_evaluations > 0:
        callbacks.append(PairedEvalCallback(
            eval_venv, callback_on_new_best=SaveVecNormalizeCallback(str(dirs["best"])),
            n_eval_episodes=eval_episodes, eval_freq=max(total // (n_evaluations * n), 1),
            log_path=str(dirs["eval"]), best_model_save_path=str(dirs["best"]),
            deterministic=True, verbose=0))
    if n_checkpoints > 0:
        callbacks.append(CheckpointCallback(
            save_freq=max(total // (n_checkpoints * n), 1), save_path=str(dirs["checkpoints"]),
            name_prefix=algo, save_vecnormalize=norm_kw is not None))
    model = ALGOS[algo](saved_hp.get("policy", "MlpPolicy"), venv, seed=seed, verbose=verbose,
                        device="cpu", tensorboard_log=str(dirs["tb"]) if tensorboard else None,
                        **hp)
    if not tensorboard:
        # without a log folder SB3 would make an empty tempdir/SB3-<time> per run: log to
        # stdout (verbose) or nowhere instead
        model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)]
                                if verbose else []))
    t0 = time.perf_counter()
    model.learn(total_timesteps=total, callback=callbacks, progress_bar=progress_bar,
                tb_log_name=algo)
    seconds = time.perf_counter() - t0
    vn = model.get_vec_normalize_env()
    meta = {**wanted, "timesteps": int(model.num_timesteps),
            "disturbance": {"keyword": d.keyword, "rough": d.rough, "unit": d.unit},
            "train_multiple": condition_multiple(condition),
            "curriculum": ({"top": CURRICULUM_TOP * d.rough, "ramp": CURRICULUM_RAMP,
                            "nominal_share": CURRICULUM_NOMINAL_SHARE}
                           if condition == "curriculum" else None),
            "action_low": np.asarray(low, np.float64).tolist(),
            "action_high": np.asarray(high, np.float64).tolist(),
            "obs_shape": list(obs_shape), "train_seconds": seconds, "versions": versions()}
    best_zip = dirs["best"] / BEST_MODEL_FILE
    used_best = best_zip.is_file() and (norm_kw is None or (dirs["best"] / VECNORM_FILE).is_file())
    if used_best:  # written before final/meta.json, which marks the run finished
        (dirs["best"] / META_FILE).write_text(json.dumps(_jsonable({**meta, "which": "best"}),
                                                         indent=2, sort_keys=True))
    save_model(model, vn, dirs["final"], {**meta, "which": "final"})
    venv.close()
    eval_venv.close()
    res = _reload(out, env_id, algo, condition, seed, saved_hp)
    res.resumed = False
    return res


def _reload(out: Path, env_id: str, algo: str, condition: str, seed: int,
            hp: dict[str, Any]) -> TrainResult:
    name = f"{algo}_{condition}"
    final = load_policy(out / "final", env_id=env_id, name=name)
    used_best = (out / "best" / META_FILE).is_file() and (out / "best" / BEST_MODEL_FILE).is_file()
    policy = load_policy(out / "best", env_id=env_id, name=name) if used_best else final
    return TrainResult(policy, final, env_id, algo, condition, int(seed),
                       int(final.meta["timesteps"]), float(final.meta.get("train_seconds", 0.0)),
                       out, used_best, resumed=True, hyperparams=hp)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer, np.floating)):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return repr(obj)
