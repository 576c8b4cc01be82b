"""PPO (Schulman et al. 2017, "Proximal Policy Optimization Algorithms") on stride envs.

Training (:func:`train_ppo`) uses Stable-Baselines3's PPO on vectorized copies of an
env (``DummyVecEnv``, or ``SubprocVecEnv`` with ``vec_env="subproc"``), each wrapped
in ``Monitor`` and gymnasium's ``RescaleAction`` to [-1, 1], under ``VecNormalize``
for the observations only (rewards are O(1) already; see :mod:`slip_envs.agents.hyperparams`).
Callbacks: an ``EvalCallback`` keeps the best model (and, through
:class:`SaveVecNormalizeCallback`, the normalization statistics it was evaluated
with); it runs the same ``eval_episodes`` starting states at every evaluation
(:class:`PairedEvalCallback`, seeds disjoint from ``slip_envs.agents.evaluate``'s), ``CheckpointCallback`` saves model + statistics periodically, TensorBoard logs
go to ``<out>/tb``, and a progress bar is shown.

Layout of ``out_dir``::

    final/model.zip, final/vecnormalize.pkl, final/meta.json   the last model
    best/best_model.zip, best/vecnormalize.pkl, best/meta.json the best evaluated model
    checkpoints/ppo_<steps>_steps.zip (+ vecnormalize)         periodic checkpoints
    monitor/<i>.monitor.csv, eval/evaluations.npz, tb/          logs

:class:`PPOPolicy` is the trained policy as a deterministic map from *raw*
observations to *raw* actions (SI units), for evaluation and analysis exactly like a
baseline:

    z = clip((x − μ) / sqrt(σ² + ε), −c, c)          VecNormalize's statistics
    a = clip(mean_net(z), −1, 1)                      the Gaussian's mean, SB3's clip
    u = clip(low + (high − low)(a + 1)/2, low, high)  RescaleAction, then the env's clip

computed in float64 on a float64 copy of the actor network. ``jacobian(x)`` = ∂u/∂x by
torch autograd through those three stages (zero where a clip is active).
"""
from __future__ import annotations

import copy
import importlib
import json
import os
import pickle
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from slip_envs._extras import require

require("train", "torch", "stable_baselines3", what="slip_envs.agents.ppo")
import torch as th  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize  # noqa: E402

from slip_envs.agents.hyperparams import hyperparams as HYPERPARAMS
from slip_envs.agents.policy import Policy

#: keys of a hyperparameter entry that rl-zoo3 consumes itself (not PPO arguments)
ZOO_KEYS = ("n_timesteps", "n_envs", "normalize", "env_wrapper", "policy")
#: evaluations by the EvalCallback over one training run
N_EVALUATIONS = 8
#: checkpoints over one training run
N_CHECKPOINTS = 4
#: episodes per EvalCallback evaluation (best-model selection)
EVAL_CALLBACK_EPISODES = 5
#: seed offset of the EvalCallback's env, so that best-model selection never sees the
#: seeds of the final evaluation (slip_envs.agents.evaluate uses seed + i, i < a few hundred)
EVAL_SEED_OFFSET = 100_000
MODEL_FILE = "model.zip"
BEST_MODEL_FILE = "best_model.zip"
VECNORM_FILE = "vecnormalize.pkl"
META_FILE = "meta.json"


def get_hyperparams(env_id: str) -> dict[str, Any]:
    """A deep copy of the rl-zoo3-format hyperparameters of ``env_id``."""
    if env_id not in HYPERPARAMS:
        raise ValueError(f"no PPO hyperparameters for env id {env_id!r}; "
                         f"known: {sorted(HYPERPARAMS)}")
    return copy.deepcopy(HYPERPARAMS[env_id])


def _make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """Env factory that works in fresh (spawned) processes too."""
    import slip_envs  # noqa: F401  (registers the ids)

    return gym.make(env_id, **kwargs)


def _wrap(env: gym.Env, specs: list[tuple[str, dict[str, Any]]]) -> gym.Env:
    """Apply rl-zoo3-style wrapper specs ("module.Class", kwargs) in order."""
    for name, kwargs in specs:
        mod, cls = name.rsplit(".", 1)
        wrapper = getattr(importlib.import_module(mod), cls)
        kw = dict(kwargs)
        if cls == "RescaleAction":  # float32 bounds: no precision warning from Box
            kw = {k: np.float32(v) if isinstance(v, (int, float)) else v for k, v in kw.items()}
        env = wrapper(env, **kw)
    return env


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
        return dict(eval(spec, {"dict": dict}))  # rl-zoo3's own convention
    raise ValueError(f"bad normalize entry {spec!r}")


def make_vec(env_id: str, n_envs: int, seed: int, *, env_kwargs: dict[str, Any] | None = None,
             wrappers: list[tuple[str, dict[str, Any]]] | None = None,
             monitor_dir: str | None = None, vec_env: str = "dummy") -> VecEnv:
    """``n_envs`` Monitor-wrapped, rescaled copies of the env in a Dummy/SubprocVecEnv."""
    if vec_env not in ("dummy", "subproc"):
        raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {vec_env!r}")
    cls = SubprocVecEnv if vec_env == "subproc" and n_envs > 1 else DummyVecEnv
    return make_vec_env(partial(_make_env, env_id), n_envs=n_envs, seed=seed,
                        env_kwargs=env_kwargs or {}, monitor_dir=monitor_dir,
                        wrapper_class=partial(_wrap, specs=wrappers or []),
                        vec_env_cls=cls)


class SeedCycle(gym.Wrapper):
    """Reset with seeds[0], seeds[1], … in turn (ignoring the seed passed to reset);
    ``restart_seeds()`` starts the cycle over. Lets every evaluation of the
    :class:`PairedEvalCallback` see the same starting states."""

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
    :class:`SeedCycle`), so that choosing the best model compares policies on equal
    terms instead of on different random starts."""

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.env_method("restart_seeds")
        return super()._on_step()


def make_eval_vec(env_id: str, seeds: list[int], *, env_kwargs: dict[str, Any] | None = None,
                  wrappers: list[tuple[str, dict[str, Any]]] | None = None) -> VecEnv:
    """One Monitor-wrapped, rescaled env that resets through ``seeds`` in turn."""
    def fn() -> gym.Env:
        return SeedCycle(_wrap(Monitor(_make_env(env_id, **(env_kwargs or {}))), wrappers or []),
                         seeds)

    return DummyVecEnv([fn])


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


# --- the deterministic policy wrapper --------------------------------------------------------
class PPOPolicy(Policy):
    """A trained SB3 PPO actor as a deterministic raw-observation → raw-action map.

    See the module docstring for the three stages. ``__call__``/``predict`` and
    ``jacobian`` share one float64 forward pass (:meth:`forward`).

    Args:
        actor: torch module mapping normalized observations (batch × n_obs) to the
            Gaussian mean in [-1, 1] action units (converted to float64 here).
        obs_mean, obs_var: VecNormalize's running mean and variance (None: no
            normalization). epsilon, clip_obs: VecNormalize's ε and c.
        action_low, action_high: the raw env's action box.
        meta: free-form facts (env id, timesteps, ...) saved with the model.
    """

    def __init__(self, actor: th.nn.Module, obs_mean: np.ndarray | None,
                 obs_var: np.ndarray | None, epsilon: float, clip_obs: float,
                 action_low: np.ndarray, action_high: np.ndarray, name: str = "ppo",
                 meta: dict[str, Any] | None = None, sb3_model: PPO | None = None,
                 vec_normalize: VecNormalize | None = None) -> None:
        self.actor = copy.deepcopy(actor).to("cpu").double().eval()
        for p in self.actor.parameters():
            p.requires_grad_(False)
        self.normalize = obs_mean is not None
        n = None if obs_mean is None else np.asarray(obs_mean).size
        self._mu = th.as_tensor(np.zeros(1) if obs_mean is None else np.asarray(obs_mean, np.float64))
        self._sd = th.as_tensor(np.ones(1) if obs_var is None
                                else np.sqrt(np.asarray(obs_var, np.float64) + float(epsilon)))
        self.epsilon, self.clip_obs = float(epsilon), float(clip_obs)
        self.low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        self._lo, self._hi = th.as_tensor(self.low), th.as_tensor(self.high)
        self.n_obs = n
        self.name = name
        self.meta = dict(meta or {})
        self.sb3_model = sb3_model
        self.vec_normalize = vec_normalize

    # the differentiable float64 forward pass
    def forward(self, x: th.Tensor) -> th.Tensor:
        """u(x) for a float64 tensor x (n_obs,) or (batch, n_obs); differentiable."""
        single = x.dim() == 1
        xb = x.reshape(1, -1) if single else x
        z = xb
        if self.normalize:
            z = th.clamp((xb - self._mu) / self._sd, -self.clip_obs, self.clip_obs)
        a = th.clamp(self.actor(z), -1.0, 1.0)
        u = self._lo + (self._hi - self._lo) * (a + 1.0) * 0.5
        u = th.minimum(th.maximum(u, self._lo), self._hi)
        return u[0] if single else u

    def action(self, state: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return self.forward(th.as_tensor(np.asarray(state, dtype=np.float64))).numpy()

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        arr = np.asarray(obs, dtype=np.float64)
        with th.no_grad():
            u = self.forward(th.as_tensor(arr)).numpy()
        return u.astype(np.float32), None

    def jacobian(self, state: np.ndarray) -> np.ndarray:
        """∂u/∂x (n_action × n_obs) by autograd through normalization, network, rescale."""
        x = th.as_tensor(np.asarray(state, dtype=np.float64).reshape(-1))
        J = th.autograd.functional.jacobian(self.forward, x)
        return J.detach().numpy().reshape(self.low.size, x.numel())

    # construction, saving, loading
    @classmethod
    def from_sb3(cls, model: PPO, vec_normalize: VecNormalize | None, action_low: Any,
                 action_high: Any, name: str = "ppo",
                 meta: dict[str, Any] | None = None) -> "PPOPolicy":
        """Wrap an SB3 PPO model (MlpPolicy) and its VecNormalize statistics."""
        pol = model.policy
        actor = th.nn.Sequential(pol.pi_features_extractor, pol.mlp_extractor.policy_net,
                                 pol.action_net)
        if vec_normalize is not None and vec_normalize.norm_obs:
            mean, var = vec_normalize.obs_rms.mean, vec_normalize.obs_rms.var
            eps, clip = vec_normalize.epsilon, vec_normalize.clip_obs
        else:
            mean = var = None
            eps, clip = 0.0, np.inf
        return cls(actor, mean, var, eps, clip, action_low, action_high, name=name,
                   meta=meta, sb3_model=model, vec_normalize=vec_normalize)

    def save(self, directory: str | os.PathLike) -> Path:
        """Write model.zip, vecnormalize.pkl and meta.json into ``directory``."""
        if self.sb3_model is None:
            raise ValueError("this PPOPolicy has no SB3 model to save")
        return save_ppo(self.sb3_model, self.vec_normalize, directory,
                        {**self.meta, "action_low": self.low.tolist(),
                         "action_high": self.high.tolist()})

    @classmethod
    def load(cls, path: str | os.PathLike, env_id: str | None = None,
             name: str = "ppo") -> "PPOPolicy":
        """See :func:`load_ppo`."""
        return load_ppo(path, env_id=env_id, name=name)


def save_ppo(model: PPO, vec_normalize: VecNormalize | None, directory: str | os.PathLike,
             meta: dict[str, Any]) -> Path:
    """Save an SB3 model with its normalization statistics and facts (meta.json)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    model.save(d / MODEL_FILE)
    if vec_normalize is not None:
        # statistics unpickled without a venv (load_ppo) lack what VecNormalize's
        # __getstate__ deletes; restore empty stand-ins so they can be saved again
        for attr, default in (("venv", None), ("class_attributes", {}), ("returns", None)):
            if attr not in vars(vec_normalize):
                setattr(vec_normalize, attr, default)
        vec_normalize.save(str(d / VECNORM_FILE))
    (d / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True))
    return d


def _find_files(path: Path) -> tuple[Path, Path | None, Path | None]:
    if path.is_dir():
        zips = [path / MODEL_FILE, path / BEST_MODEL_FILE]
        z = next((p for p in zips if p.is_file()), None)
        if z is None:
            raise FileNotFoundError(f"no {MODEL_FILE} or {BEST_MODEL_FILE} in {path}")
    elif path.is_file():
        z = path
    elif path.with_suffix(".zip").is_file():
        z = path.with_suffix(".zip")
    else:
        raise FileNotFoundError(f"no model at {path}")
    # statistics beside the zip, or in rl-zoo3's <dir>/<env name>/vecnormalize.pkl (also
    # used for its best_model.zip: the only vecnormalize.pkl one level down)
    vn = next((p for p in (z.parent / VECNORM_FILE, z.parent / z.stem / VECNORM_FILE)
               if p.is_file()), None)
    if vn is None:
        below = sorted(z.parent.glob(f"*/{VECNORM_FILE}"))
        vn = below[0] if len(below) == 1 else None
    meta = z.parent / META_FILE
    return z, vn, meta if meta.is_file() else None


def load_ppo(path: str | os.PathLike, env_id: str | None = None, name: str = "ppo"
             ) -> PPOPolicy:
    """Load a PPOPolicy saved by :func:`save_ppo` (or by rl-zoo3).

    ``path``: a directory holding model.zip/best_model.zip, or the zip itself. The
    VecNormalize statistics are read from vecnormalize.pkl beside it (without them the
    policy sees raw observations). The action box comes from meta.json, or from
    ``gym.make(env_id)`` when there is no meta.json.
    """
    z, vn_path, meta_path = _find_files(Path(path))
    meta: dict[str, Any] = json.loads(meta_path.read_text()) if meta_path else {}
    env_id = env_id or meta.get("env_id")
    if "action_low" in meta and "action_high" in meta:
        low, high = meta["action_low"], meta["action_high"]
    elif env_id is not None:
        env = _make_env(env_id)
        low, high = env.action_space.low, env.action_space.high
        env.close()
    else:
        raise ValueError(f"{z}: no meta.json beside the model; give the env id")
    meta.setdefault("env_id", env_id)
    model = PPO.load(str(z), device="cpu")
    vn = None
    if vn_path is not None:
        with open(vn_path, "rb") as f:
            vn = pickle.load(f)
    return PPOPolicy.from_sb3(model, vn, low, high, name=name, meta=meta)


# --- training -------------------------------------------------------------------------------
@dataclass
class TrainResult:
    """What :func:`train_ppo` produced."""

    policy: PPOPolicy  # the best evaluated model if there was an evaluation, else the last
    final_policy: PPOPolicy
    env_id: str
    timesteps: int
    seconds: float
    out_dir: Path
    used_best: bool
    hyperparams: dict[str, Any] = field(default_factory=dict)

    @property
    def steps_per_second(self) -> float:
        return self.timesteps / self.seconds if self.seconds > 0 else float("nan")


def train_ppo(env_id: str, out_dir: str | os.PathLike, *, timesteps: int | None = None,
              seed: int = 0, n_envs: int | None = None, vec_env: str = "dummy",
              env_kwargs: dict[str, Any] | None = None, progress_bar: bool = True,
              eval_episodes: int = EVAL_CALLBACK_EPISODES, n_evaluations: int = N_EVALUATIONS,
              n_checkpoints: int = N_CHECKPOINTS, verbose: int = 0,
              tensorboard: bool = True, torch_threads: int | None = 1,
              overrides: dict[str, Any] | None = None) -> TrainResult:
    """Train PPO on ``env_id`` with the hyperparameters of :mod:`slip_envs.agents.hyperparams`.

    Args:
        out_dir: where models, checkpoints and logs go (module docstring).
        timesteps: total env steps (strides); default the entry's ``n_timesteps``.
        seed: seeds PPO, the training envs (seed + i) and the eval env.
        n_envs: parallel env copies; default the entry's ``n_envs``.
        vec_env: "dummy" or "subproc" (worth it only for envs much slower than PPO).
        env_kwargs: keyword overrides for ``gym.make`` (training and evaluation).
        eval_episodes, n_evaluations: EvalCallback episodes per evaluation and number of
            evaluations; n_checkpoints: number of checkpoints (0 disables).
        torch_threads: torch intra-op threads (1 is fastest for these small nets on a
            shared machine; None leaves torch's default).
        overrides: hyperparameter overrides (rl-zoo3 keys or PPO arguments).
    """
    hp = get_hyperparams(env_id)
    hp.update(overrides or {})
    saved_hp = copy.deepcopy(hp)
    total = int(timesteps if timesteps is not None else hp["n_timesteps"])
    n = int(n_envs if n_envs is not None else hp.get("n_envs", 1))
    if total < 1 or n < 1:
        raise ValueError(f"timesteps and n_envs must be >= 1, got {total} and {n}")
    for k in ZOO_KEYS:
        hp.pop(k, None)
    policy_name = saved_hp.get("policy", "MlpPolicy")
    norm_kw = normalize_kwargs(saved_hp.get("normalize"))
    wrappers = wrapper_specs(saved_hp.get("env_wrapper"))
    # a rollout must not be longer than the budget (tiny test runs)
    n_steps = max(2, min(int(hp.get("n_steps", 2048)), -(-total // n)))
    if n_steps < int(hp.get("n_steps", 2048)):  # one rollout, one minibatch
        hp["batch_size"] = n_steps * n
    hp["n_steps"] = n_steps
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))

    out = Path(out_dir)
    dirs = {k: out / k for k in ("final", "best", "checkpoints", "monitor", "eval", "tb")}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    venv = make_vec(env_id, n, seed, env_kwargs=env_kwargs, wrappers=wrappers,
                    monitor_dir=str(dirs["monitor"]), vec_env=vec_env)
    eval_seeds = [seed + EVAL_SEED_OFFSET + i for i in range(max(eval_episodes, 1))]
    eval_venv = make_eval_vec(env_id, eval_seeds, env_kwargs=env_kwargs, wrappers=wrappers)
    if norm_kw is not None:
        norm_kw.setdefault("gamma", hp.get("gamma", 0.99))
        venv = VecNormalize(venv, **norm_kw)
        eval_venv = VecNormalize(eval_venv, **{**norm_kw, "training": False,
                                               "norm_reward": False})
    raw = _make_env(env_id, **(env_kwargs or {}))
    low, high = raw.action_space.low, raw.action_space.high
    raw.close()

    callbacks: list[BaseCallback] = []
    if n_evaluations > 0:
        callbacks.append(PairedEvalCallback(
            eval_venv, callback_on_new_best=SaveVecNormalizeCallback(str(dirs["best"])),
            n_eval_episodes=eval_episodes, eval_freq=max(total // (n_evaluations * n), 1),
            log_path=str(dirs["eval"]), best_model_save_path=str(dirs["best"]),
            deterministic=True, verbose=0))
    if n_checkpoints > 0:
        callbacks.append(CheckpointCallback(
            save_freq=max(total // (n_checkpoints * n), 1), save_path=str(dirs["checkpoints"]),
            name_prefix="ppo", save_vecnormalize=norm_kw is not None))
    model = PPO(policy_name, venv, seed=seed, verbose=verbose, device="cpu",
                tensorboard_log=str(dirs["tb"]) if tensorboard else None, **hp)
    t0 = time.perf_counter()
    model.learn(total_timesteps=total, callback=callbacks, progress_bar=progress_bar,
                tb_log_name="ppo")
    seconds = time.perf_counter() - t0
    vn = model.get_vec_normalize_env()
    meta = {"env_id": env_id, "env_kwargs": env_kwargs or {}, "seed": seed,
            "timesteps": int(model.num_timesteps), "n_envs": n, "hyperparams": _jsonable(saved_hp),
            "action_low": np.asarray(low, np.float64).tolist(),
            "action_high": np.asarray(high, np.float64).tolist()}
    save_ppo(model, vn, dirs["final"], {**meta, "which": "final"})
    final = load_ppo(dirs["final"], name="ppo")
    best_zip = dirs["best"] / BEST_MODEL_FILE
    used_best = best_zip.is_file() and (norm_kw is None or (dirs["best"] / VECNORM_FILE).is_file())
    if used_best:
        (dirs["best"] / META_FILE).write_text(json.dumps({**meta, "which": "best"}, indent=2,
                                                         sort_keys=True))
        policy = load_ppo(dirs["best"], name="ppo")
    else:
        policy = final
    venv.close()
    eval_venv.close()
    return TrainResult(policy, final, env_id, int(model.num_timesteps), seconds, out,
                       used_best, saved_hp)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return repr(obj)
