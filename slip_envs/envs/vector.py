"""StrideVectorEnv: N copies of one StrideEnv, all N strides in one batched call.

Every registered id has this as its ``vector_entry_point`` (Gymnasium >= 1.0)::

    venv = gym.make_vec("slip_envs/SLIP-v0", num_envs=1024,
                        vectorization_mode="vector_entry_point", roughness=0.01)

The keyword options are the single env's (``gym.make`` has the same ones), plus
``max_episode_steps`` (make_vec passes the id's 200) and ``autoreset_mode``
(:class:`gymnasium.vector.AutoresetMode`; default ``NEXT_STEP``, Gymnasium's default, also
``SAME_STEP`` and ``DISABLED``, with the semantics of :class:`gymnasium.vector.SyncVectorEnv`).

Equivalence: sub-env i behaves exactly as ``gym.make(id, **kwargs)`` reset with seed
``seed + i`` (or ``seed[i]``): the same observations, rewards, terminations,
truncations (after ``max_episode_steps`` strides, as Gymnasium's TimeLimit) and infos,
bit for bit. Each sub-env owns its RNG (``seeding.np_random``, as ``gym.Env``); its reset
noise, kick and terrain draws call the single env's own rules (``_initial_state``,
``_kick``, ``_next_ground``) with that RNG, so they consume it exactly as the single env
does. The kick and terrain rules get all stepping sub-envs at once (:class:`SubEnvDraws`:
one draw per sub-env from its own generator, one compiled loop for uniform draws); the
reset rule runs once per sub-env that resets. The reward and termination rules are the
single env's, evaluated on (N,) columns.

Per step the work outside the strides is a fixed number of numpy (and small compiled)
calls, not a Python loop over the N sub-envs, except for the sub-envs that reset
(``_initial_state`` each) and, with ``kick_std`` > 0, a C-level map over the generators
for the normal draws (numpy's ziggurat is not reachable through ctypes).

The strides: ``model.stride_batch(states, actions, grounds)`` when
``isinstance(model, HasStrideBatch)`` (on one numba thread below ``THREADED_MIN_ROWS``
rows), else a plain loop over ``model.stride`` (the fallback, also used with a warning
if a batch lacks an info key the env reports).

``step(actions)``: actions of shape (N, m), real numbers (validated like the single
env's, the offending row named; a NaN even in a row that is about to autoreset is an
error). Returns float32 observations (N, n), float64 rewards (N,), bool terminations
and truncations (N,), and infos in Gymnasium's vector layout: ``infos[key]`` an array
over the N sub-envs with ``infos["_" + key]`` the bool mask of the sub-envs that
reported it. The step keys are the single env's; float facts are float64 arrays
with NaN where the single env says None, ``failure`` an object array of names or None,
``action_clipped`` a bool array. Sub-envs that were reset instead (autoreset) report the
reset info (``state`` (N, n) float64, ``ground``). ``SAME_STEP`` adds ``final_obs``
and ``final_info`` as SyncVectorEnv does.

``reset(seed=None | int | list, options=None)``: ``options`` as the single env's, where
``options["state"]`` may also be an (N, n) array (one state per sub-env), plus
Gymnasium's ``options["reset_mask"]`` (a bool (N,) array: reset only those sub-envs).

``set_levels(keyword, levels)``: a disturbance level per sub-env (``roughness`` or
``kick_std``): sub-env i then behaves as the single env made with ``keyword=levels[i]``
(e.g. one robustness curve, every level × every episode, in one vector env).
``subset(rows)``: a vector env of some of the sub-envs that continues them exactly.

``render()``: the frame of sub-env 0 (``rgb_array``), or its window (``human``).
"""
from __future__ import annotations

import copy
import ctypes
import functools
import importlib
import warnings
from typing import Any

import numba
import numpy as np
from gymnasium import error as gym_error
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from slip_envs.envs.base import OUT_OF_BOUNDS, RENDER_MODES, StrideEnv, exp_each
from slip_envs.models.base import (
    CODE_OK,
    FAILURE_CODES,
    FAILURES,
    HasStrideBatch,
    Model,
    StrideBatch,
    real_array,
)

#: the entry point of every registered vector env: "slip_envs.envs.vector:" followed by
#: the single env's "module.Class" (resolved by this module's ``__getattr__``)
VECTOR_ENTRY_PREFIX = "slip_envs.envs.vector:"
#: Stride.info keys every env reports (beyond the env's STRIDE_INFO)
BASE_STRIDE_INFO = ("stride_length", "energy")
#: failure code -> name, as an object array for vectorized lookup
_FAILURE_NAMES = np.array([FAILURE_CODES[c] for c in range(len(FAILURES) + 1)], dtype=object)
_CODE_OF = {name: code for code, name in FAILURE_CODES.items()}
#: float step-info keys of every env, in the single env's order
_FLOAT_KEYS = ("t_stance", "t_flight", "duty_factor", "period", "stride_length", "energy")
#: batches of fewer rows run ``stride_batch`` on one numba thread [rows]: a few hundred
#: rows of a few µs each is far below the work at which starting threads pays, and on a
#: machine shared with other jobs a parallel region waits for its slowest thread
#: (measured: a 90-row SLIP batch 16 ms on 2 threads of a loaded 2-core machine, 0.6 ms
#: on one); every row is computed alone, so the results are the same bits either way
THREADED_MIN_ROWS = 1024
#: the disturbance keywords whose level a sub-env may hold of its own (``set_levels``)
LEVEL_KEYWORDS = ("roughness", "kick_std")


def vector_entry_point(entry_point: str) -> str:
    """The vector entry point registered for a single env's ``"module:Class"``."""
    return VECTOR_ENTRY_PREFIX + entry_point.replace(":", ".")


def __getattr__(name: str) -> Any:
    """``slip_envs.envs.vector:<module>.<Class>`` -> a creator of StrideVectorEnv over
    that StrideEnv subclass (what Gymnasium's ``make_vec`` calls with ``num_envs`` and
    the keyword options)."""
    module, _, cls_name = name.rpartition(".")
    if not module:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:
        env_cls = getattr(importlib.import_module(module), cls_name)
    except (ImportError, AttributeError):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}: "
                             f"{module}.{cls_name} does not exist") from None
    if not (isinstance(env_cls, type) and issubclass(env_cls, StrideEnv)):
        raise AttributeError(f"{module}.{cls_name} is not a StrideEnv subclass")
    return functools.partial(StrideVectorEnv, env_cls)


def loop_stride_batch(model: Model, states: np.ndarray, actions: np.ndarray,
                      grounds: np.ndarray, keys: tuple[str, ...]) -> StrideBatch:
    """N strides by a plain loop over ``model.stride``, as a StrideBatch with the info
    ``keys`` (NaN where a stride's info lacks one)."""
    n = len(states)
    out = np.full(states.shape, np.nan)
    code = np.zeros(n, dtype=np.int64)
    t_stance = np.empty(n)
    t_flight = np.empty(n)
    info = {k: np.full(n, np.nan) for k in keys}
    for i, g in enumerate(grounds.tolist()):
        s = model.stride(states[i], actions[i], ground=g)
        if s.failure is None:
            out[i] = s.state
        else:
            code[i] = _CODE_OF[s.failure]
        t_stance[i] = s.t_stance
        t_flight[i] = s.t_flight
        for k in keys:
            v = s.info.get(k)
            if isinstance(v, (float, int, np.floating, np.integer)):
                info[k][i] = v
    return StrideBatch(out, code, t_stance, t_flight, info)


def _ndim(value: Any) -> int:
    try:
        return int(np.ndim(value))
    except ValueError:  # a ragged nested list: let the single env's check name it
        return -1


def _seeds(seed: Any, n: int) -> list[int | None]:
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed as a list must have num_envs = {n} entries, got {len(seeds)}")
    return seeds


@njit(cache=True)
def _uniform_rows(next_double, states, rows, low, span, out):
    """``out[j] = low + span * next_double(states[rows[j]])``: one uniform draw from each
    row's bit generator, by numpy's own formula for ``Generator.uniform(low, high)`` with
    ``span = high - low`` (the bit generator's C ``next_double`` through its ctypes
    interface, so each generator's stream advances exactly as that call advances it)."""
    for j in range(rows.shape[0]):
        out[j] = low + span * next_double(states[rows[j]])


@njit(cache=True)
def _outside_box(x, low, high):
    """(N,) bool: rows of ``x`` (N, n) with a coordinate below ``low`` or above ``high``
    (n,) (NaN is neither, as with numpy's comparisons)."""
    out = np.zeros(x.shape[0], dtype=np.bool_)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            if x[i, j] < low[j] or x[i, j] > high[j]:
                out[i] = True
                break
    return out


def _next_double_address(rng: np.random.Generator) -> int:
    return ctypes.cast(rng.bit_generator.ctypes.next_double, ctypes.c_void_p).value or 0


class SubEnvRNGs:
    """The N sub-envs' own random generators (``seeding.np_random``, as ``gym.Env``'s
    ``np_random``), and draws from many of them in one call.

    ``rngs[i]`` is sub-env i's generator (seeded from entropy on first use, as
    ``gym.Env.np_random``); ``rngs.seed(i, seed)`` reseeds it; ``rngs.draws(rows)`` is a
    :class:`SubEnvDraws` over those sub-envs, which the env's hooks use as they use one
    generator. Uniform draws go through one compiled loop over the generators' C state
    (their ctypes interface: :func:`_uniform_rows`); the draw of each row equals the
    generator's own ``uniform`` call bit for bit and advances it the same way.
    """

    def __init__(self, n: int) -> None:
        self._gens = np.full(n, None, dtype=object)  # the Generators (None: not made yet)
        self._made = np.zeros(n, dtype=bool)  # which sub-envs have a generator yet
        self._states = np.zeros(n, dtype=np.uintp)  # each generator's C state address
        self._next_double = None  # the ctypes next_double of the first generator made
        self._first_double = 0  # ... its address
        self._one_kind = True  # every generator made has that next_double (PCG64 all)

    def __len__(self) -> int:
        return len(self._gens)

    def __getstate__(self) -> dict[str, Any]:
        # the C addresses belong to these generators in this process: a copy (pickle,
        # deepcopy) keeps the generators only and finds its own copies' addresses
        return {"gens": list(self._gens)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        gens = state["gens"]
        self.__init__(len(gens))
        for i, rng in enumerate(gens):
            if rng is not None:
                self._set(i, rng)

    def __getitem__(self, i: int) -> np.random.Generator:
        rng = self._gens[i]
        if rng is None:
            rng = self._set(i, seeding.np_random()[0])
        return rng

    def seed(self, i: int, seed: int | None) -> np.random.Generator:
        """Sub-env i's generator, reseeded as ``gym.Env.reset(seed=seed)`` does."""
        return self._set(i, seeding.np_random(seed)[0])

    def _set(self, i: int, rng: np.random.Generator) -> np.random.Generator:
        interface = rng.bit_generator.ctypes
        address = _next_double_address(rng)
        if self._next_double is None:
            self._next_double, self._first_double = interface.next_double, address
        elif address != self._first_double:
            self._one_kind = False  # another bit generator: draw through its methods
        self._gens[i] = rng
        self._states[i] = interface.state_address
        self._made[i] = True
        return rng

    def draws(self, rows: np.ndarray) -> "SubEnvDraws":
        """The draws of the sub-envs ``rows`` (an int array), in that order."""
        rows = np.ascontiguousarray(rows, dtype=np.intp)
        for i in rows[~self._made[rows]].tolist():
            self[i]  # as gym.Env.np_random: seeded from entropy on first use
        return SubEnvDraws(self, rows)


class SubEnvDraws:
    """Random draws for the sub-envs ``rows``: each method returns an (R,) array whose
    row j is the same method's scalar draw on sub-env ``rows[j]``'s own generator
    (bit for bit, the generator advanced as by that call). What the env hooks
    (:meth:`StrideEnv._next_ground`, :meth:`StrideEnv._kick`) call on a generator."""

    def __init__(self, rngs: SubEnvRNGs, rows: np.ndarray) -> None:
        self._rngs = rngs
        self.rows = rows

    def uniform(self, low: float, high: float) -> np.ndarray:
        """One U(low, high) draw per row, as ``Generator.uniform(low, high)``."""
        low, high = float(low), float(high)
        out = np.empty(self.rows.shape[0])
        rngs = self._rngs
        if rngs._one_kind:
            _uniform_rows(rngs._next_double, rngs._states, self.rows, low, high - low, out)
        else:
            for j, i in enumerate(self.rows.tolist()):
                out[j] = rngs[i].uniform(low, high)
        return out

    def normal(self, loc: float, scale: float) -> np.ndarray:
        """One N(loc, scale) draw per row, as ``Generator.normal(loc, scale)``, which
        is ``loc + scale * standard_normal()`` in numpy's C code (the ziggurat method,
        not exposed through ctypes: a C-level map over the generators)."""
        gens = self._rngs._gens[self.rows]
        z = np.fromiter(map(np.random.Generator.standard_normal, gens), dtype=np.float64,
                        count=gens.size)
        return float(loc) + float(scale) * z


class StrideVectorEnv(VectorEnv):
    """N sub-envs of one StrideEnv class stepped together; see the module docstring.

    Attributes: ``env`` (one instance of the single env holding the shared configuration:
    spaces, model, rules; it also renders sub-env 0), ``model``, ``states`` (N, n) float64
    section states, ``grounds`` (N,) absolute ground heights [m], ``elapsed_steps`` (N,).
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 2,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, env_class: type[StrideEnv], num_envs: int = 1, *,
                 max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, **kwargs: Any) -> None:
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
                isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int)
                or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be None or an integer >= 1, "
                             f"got {max_episode_steps!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of "
                             f"{[m.value for m in AutoresetMode]}, got {autoreset_mode!r}") from None
        self.env = env_class(render_mode=render_mode, **kwargs)
        self._kwargs = dict(kwargs)  # the single env's options, for subset()
        self.model = self.env.model
        self.num_envs = int(num_envs)
        self.max_episode_steps = max_episode_steps
        self.autoreset_mode = mode
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.single_observation_space = self.env.observation_space
        self.single_action_space = self.env.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n, m = self.single_observation_space.shape[0], self.single_action_space.shape[0]
        self._n, self._m = n, m
        self._o_low = self.single_observation_space.low.astype(np.float64)
        self._o_high = self.single_observation_space.high.astype(np.float64)
        self._a_low = self.single_action_space.low.astype(np.float64)
        self._a_high = self.single_action_space.high.astype(np.float64)
        self._info_keys = BASE_STRIDE_INFO + tuple(self.env.STRIDE_INFO)
        N = self.num_envs
        self.states = np.zeros((N, n))
        self.grounds = np.zeros(N)
        self.elapsed_steps = np.zeros(N, dtype=np.int64)
        self._autoreset = np.zeros(N, dtype=bool)
        self._rngs = SubEnvRNGs(N)
        self._needs_reset = True
        self._batch_warned = False
        self._batch_model: tuple[Model, bool] | None = None  # (model, has stride_batch)
        #: per sub-env disturbance levels (set_levels); None: the shared env attribute
        self._levels: dict[str, np.ndarray | None] = {k: None for k in LEVEL_KEYWORDS}

    # ---- per-env RNGs ------------------------------------------------------------
    def _rng(self, i: int) -> np.random.Generator:
        """Sub-env i's generator (seeded from entropy on first use, as gym.Env.np_random)."""
        return self._rngs[i]

    # ---- reset -------------------------------------------------------------------
    def _option_states(self, options: dict[str, Any] | None) -> np.ndarray | list | None:
        """None (random starts), or the validated start state(s): one (n,) or (N, n)."""
        if not isinstance(options, dict) or "state" not in options or _ndim(options["state"]) != 2:
            return self.env.parse_reset_options(options)
        value = options["state"]
        rows = real_array(value, "options['state']", (self.num_envs, self._n),
                          self.model.state_names)
        self.env.parse_reset_options({k: v for k, v in options.items() if k != "state"})
        return [self.env.check_state(r, f"options['state'][{i}]") for i, r in enumerate(rows)]

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        N = self.num_envs
        seeds = _seeds(seed, N)
        mask = np.ones(N, dtype=bool)
        if isinstance(options, dict) and "reset_mask" in options:
            options = dict(options)
            mask = options.pop("reset_mask")
            if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                    and mask.shape == (N,) and mask.any()):
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape "
                                 f"({N},) with at least one True, got {mask!r}")
        given = self._option_states(options)
        for i in np.flatnonzero(mask).tolist():
            if seeds[i] is not None:
                self._rngs.seed(i, seeds[i])
            if given is None:
                start = np.asarray(self.env._initial_state(self._rngs[i]), dtype=np.float64)
            else:
                start = given[i] if isinstance(given, list) else given
            self.states[i] = start
        self.grounds[mask] = 0.0
        self.elapsed_steps[mask] = 0
        self._autoreset[mask] = False
        self._needs_reset = False
        infos = self._reset_info(mask)
        if mask[0]:
            self._sync_env0_reset()
        return self._obs(), infos

    def _reset_info(self, rows: np.ndarray) -> dict[str, Any]:
        state = np.full((self.num_envs, self._n), np.nan)
        state[rows] = self.states[rows]
        ground = np.where(rows, 0.0, np.nan)
        return {"state": state, "_state": rows.copy(), "ground": ground, "_ground": rows.copy()}

    def _obs(self) -> np.ndarray:
        return np.clip(self.states, self._o_low, self._o_high).astype(np.float32)

    # ---- step --------------------------------------------------------------------
    def _check_actions(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        a = real_array(actions, "actions", (self.num_envs, self._m), self.model.action_names)
        clipped = np.clip(a, self._a_low, self._a_high)
        return clipped, (clipped != a).any(axis=1)

    def _strides(self, states: np.ndarray, actions: np.ndarray,
                 grounds: np.ndarray) -> StrideBatch:
        model = self.model
        if len(states) == 0:
            return loop_stride_batch(model, states, actions, grounds, self._info_keys)
        if self._batch_model is None or self._batch_model[0] is not model:
            # (a runtime Protocol check costs ~10 µs: once per model, not per step)
            self._batch_model = (model, isinstance(model, HasStrideBatch))
        if self._batch_model[1] and not self._batch_warned:
            if len(states) >= THREADED_MIN_ROWS:
                batch = model.stride_batch(states, actions, grounds)
            else:
                threads = numba.get_num_threads()
                numba.set_num_threads(1)
                try:
                    batch = model.stride_batch(states, actions, grounds)
                finally:
                    numba.set_num_threads(threads)
            missing = [k for k in self._info_keys if k not in batch.info]
            if not missing:
                return batch
            warnings.warn(f"{type(model).__name__}.stride_batch reports no {missing} in its "
                          f"info, which {type(self.env).__name__} reports; falling back to "
                          f"a loop over stride()", RuntimeWarning, stacklevel=3)
            self._batch_warned = True
        return loop_stride_batch(model, states, actions, grounds, self._info_keys)

    def subset(self, rows: Any) -> "StrideVectorEnv":
        """A new vector env of the sub-envs ``rows`` (indices, in that order) that goes on
        exactly where they are: their states, grounds, elapsed steps, pending
        autoresets, levels and copies of their RNGs, under the same options (this env is
        left as it was). E.g. to stop stepping the sub-envs whose episodes are over.
        Its renderer (if any) shows its sub-env 0 from its first step on."""
        idx = np.asarray(rows)
        if idx.ndim != 1 or idx.size == 0 or idx.dtype.kind not in "iu" \
                or idx.min() < 0 or idx.max() >= self.num_envs \
                or np.unique(idx).size != idx.size:
            raise ValueError(f"rows must be distinct sub-env indices in [0, {self.num_envs}), "
                             f"at least one, got {rows!r}")
        if self._needs_reset:
            raise gym_error.ResetNeeded("call reset() before subset()")
        out = StrideVectorEnv(type(self.env), int(idx.size),
                              max_episode_steps=self.max_episode_steps,
                              autoreset_mode=self.autoreset_mode,
                              render_mode=self.render_mode, **self._kwargs)
        out.states[:] = self.states[idx]
        out.grounds[:] = self.grounds[idx]
        out.elapsed_steps[:] = self.elapsed_steps[idx]
        out._autoreset[:] = self._autoreset[idx]
        for j, i in enumerate(idx.tolist()):
            if self._rngs._made[i]:  # a generator not made yet stays unmade in the copy
                out._rngs._set(j, copy.deepcopy(self._rngs._gens[i]))
        for key, own in self._levels.items():
            out._levels[key] = None if own is None else own[idx].copy()
        out._batch_warned = self._batch_warned
        out._needs_reset = False
        return out

    # ---- disturbance levels ------------------------------------------------------
    def set_levels(self, keyword: str, levels: Any = None) -> None:
        """Give every sub-env a disturbance level of its own.

        ``keyword``: one of ``LEVEL_KEYWORDS`` ("roughness" [m], "kick_std" [the kicked
        coordinate's unit]). ``levels``: N real numbers >= 0; from the next stride on,
        sub-env i draws its kicks or ground heights as ``gym.make(id, keyword=levels[i])``
        does (the single env's own rule, with sub-env i's RNG; a level of 0 draws
        nothing). None: every sub-env follows the shared value ``self.env.<keyword>``
        again. Levels survive resets and autoresets.
        """
        if keyword not in LEVEL_KEYWORDS:
            raise ValueError(f"keyword must be one of {LEVEL_KEYWORDS}, got {keyword!r}")
        if levels is None:
            self._levels[keyword] = None
            return
        values = real_array(levels, f"levels of {keyword}", (self.num_envs,))
        bad = np.flatnonzero(~np.isfinite(values) | (values < 0.0))
        if bad.size:
            raise ValueError(f"levels of {keyword} must be finite and >= 0; sub-env "
                             f"{int(bad[0])} has {values[bad[0]]!r}")
        if keyword == "kick_std" and self.env.KICK_INDEX is None and values.any():
            raise ValueError(f"{type(self.env).__name__} has no kick; kick_std must be 0")
        self._levels[keyword] = values.copy()

    def levels(self, keyword: str) -> np.ndarray:
        """The (N,) levels of ``keyword`` the sub-envs draw with now (a copy)."""
        if keyword not in LEVEL_KEYWORDS:
            raise ValueError(f"keyword must be one of {LEVEL_KEYWORDS}, got {keyword!r}")
        own = self._levels[keyword]
        return own.copy() if own is not None else np.full(self.num_envs,
                                                          float(getattr(self.env, keyword)))

    def _disturb(self, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The random draws of the stepped sub-envs ``act``, each with its own RNG in the
        single env's order (the kick, then the next ground): adds the kicks to
        ``self.states``; returns (kicks (N,), next grounds (N,))."""
        env = self.env
        N = self.num_envs
        kicks = np.zeros(N)
        if self._levels["kick_std"] is None and self._levels["roughness"] is None:
            # shared levels: every stepped sub-env's draws at once (SubEnvDraws), each
            # row from its own generator in the single env's order
            next_ground = self.grounds.copy()
            next_ground[act] = 0.0
            if env.kick_std > 0.0 or env.roughness > 0.0:
                draws = self._rngs.draws(act)
                if env.kick_std > 0.0:
                    kicks[act] = env._kick(draws)
                    self.states[act, env.KICK_INDEX] += kicks[act]
                if env.roughness > 0.0:
                    next_ground[act] = env._next_ground(draws)
            return kicks, next_ground
        own = self._levels["kick_std"]
        if own is None:
            kick_rows = act.tolist() if env.kick_std > 0.0 else []
            sigma = [env.kick_std] * N if kick_rows else []
        else:
            kick_rows = [i for i in act.tolist() if own[i] > 0.0]
            sigma = own.tolist()
        for i in kick_rows:
            kicks[i] = float(self._rng(i).normal(0.0, sigma[i]))
        if kick_rows:
            self.states[kick_rows, env.KICK_INDEX] += kicks[kick_rows]
        next_ground = self.grounds.copy()
        next_ground[act] = 0.0
        own = self._levels["roughness"]
        if own is None:
            if env.roughness > 0.0:
                for i in act.tolist():
                    next_ground[i] = env._next_ground(self._rng(i))
            return kicks, next_ground
        shared = env.roughness
        try:  # the single env's rule reads its roughness: lend it each sub-env's level
            for i in act.tolist():
                if own[i] > 0.0:
                    env.roughness = float(own[i])
                    next_ground[i] = env._next_ground(self._rng(i))
        finally:
            env.roughness = shared
        return kicks, next_ground

    def step(self, actions: Any):
        if self._needs_reset:
            raise gym_error.ResetNeeded("call reset() before step()")
        N = self.num_envs
        a, clipped = self._check_actions(actions)
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            raise ValueError(f"sub-envs {np.flatnonzero(self._autoreset).tolist()} ended; with "
                             f"autoreset_mode DISABLED reset them with options['reset_mask']")
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            reset_rows = self._autoreset.copy()
        else:
            reset_rows = np.zeros(N, dtype=bool)
        stepped = ~reset_rows
        act = np.flatnonzero(stepped)
        env = self.env
        kicks, next_ground = self._disturb(act)
        starts = self.states[act]
        acts = a[act]
        batch = self._strides(starts, acts, next_ground[act] - self.grounds[act])
        ok = batch.code == CODE_OK
        new = batch.state
        x = new.T
        oob = ok & _outside_box(new, self._o_low, self._o_high)
        failure = _FAILURE_NAMES[batch.code]
        failure[oob] = OUT_OF_BOUNDS
        rule = env._extra_failure(x)
        if rule is not None:
            hit = ok & ~oob & np.asarray(rule[1], dtype=bool)
            failure[hit] = rule[0]
        with np.errstate(invalid="ignore"):
            reward_rows = np.where(ok, env._reward(x, acts.T, exp_each), 0.0)
        # update the stepped sub-envs (a failed stride keeps its start state and ground)
        done_rows = act[ok]
        self.states[done_rows] = new[ok]
        self.grounds[done_rows] = next_ground[done_rows]
        self.elapsed_steps[act] += 1

        rewards = np.zeros(N)
        rewards[act] = reward_rows
        terminated = np.zeros(N, dtype=bool)
        terminated[act] = failure != None  # noqa: E711 (elementwise on an object array)
        truncated = np.zeros(N, dtype=bool)
        if self.max_episode_steps is not None:
            truncated[act] = self.elapsed_steps[act] >= self.max_episode_steps
        full = self._step_info(stepped, act, batch, ok, failure, clipped, kicks)
        infos = full
        if self.render_mode is not None and stepped[0]:
            self._sync_env0_step(starts[0], acts[0], next_ground[0])

        # autoreset
        ended = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(N, None, dtype=object)
            obs_now = self._obs()
            for i in np.flatnonzero(ended).tolist():
                final_obs[i] = obs_now[i]
            infos = self._only(full, ~ended)
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"] = self._only(full, ended)
            infos["_final_info"] = ended.copy()
            reset_rows = ended
        if reset_rows.any():
            for i in np.flatnonzero(reset_rows).tolist():
                self.states[i] = self.env._initial_state(self._rngs[i])
            self.grounds[reset_rows] = 0.0
            self.elapsed_steps[reset_rows] = 0
            r_info = self._reset_info(reset_rows)
            infos["state"], infos["_state"] = r_info["state"], r_info["_state"]
            infos["ground"] = np.where(reset_rows, 0.0, infos["ground"])
            infos["_ground"] = infos["_ground"] | reset_rows
            if reset_rows[0]:
                self._sync_env0_reset()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            self._autoreset[:] = False
        else:
            self._autoreset = ended
        if self.render_mode == "human":
            self.env.render()
        return self._obs(), rewards, terminated, truncated, infos

    def _step_info(self, stepped: np.ndarray, act: np.ndarray, batch: StrideBatch,
                   ok: np.ndarray, failure: np.ndarray, clipped: np.ndarray,
                   kicks: np.ndarray) -> dict[str, Any]:
        """The single env's step info keys over the N sub-envs (NaN / None / False where
        a sub-env did not step)."""
        N = self.num_envs
        env = self.env
        t_stance, t_flight = batch.t_stance, batch.t_flight
        with np.errstate(invalid="ignore"):
            rows = {
                "t_stance": t_stance,
                "t_flight": t_flight,
                "duty_factor": batch.duty_factor,
                "period": t_stance + t_flight,
                "stride_length": np.where(ok, batch.info["stride_length"], np.nan),
                "energy": np.where(ok, env._absolute_energy(batch.info["energy"],
                                                             self.grounds[act]), np.nan),
            }
        every = act.size == N  # no sub-env was reset instead: the rows are the columns
        infos: dict[str, Any] = {}
        for key in _FLOAT_KEYS:
            if every:
                col = np.array(rows[key], dtype=np.float64)
            else:
                col = np.full(N, np.nan)
                col[act] = rows[key]
            infos[key] = col
        if every:
            fail = failure.copy()
        else:
            fail = np.full(N, None, dtype=object)
            fail[act] = failure
        infos["failure"] = fail
        infos["ground"] = np.where(stepped, self.grounds, np.nan)
        infos["action_clipped"] = clipped & stepped
        for key in env.STRIDE_INFO:
            col = np.full(N, np.nan)
            col[act] = np.where(ok, batch.info[key], np.nan)
            infos[key] = col
        for key, i in env.STATE_INFO:
            infos[key] = np.where(stepped, self.states[:, i], np.nan)
        if env.KICK_INDEX is not None:
            infos["kick"] = np.where(stepped, kicks, np.nan)
        for key in list(infos):
            infos["_" + key] = stepped.copy()
        return infos

    @staticmethod
    def _blank(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """``values`` with the rows not in ``keep`` set to NaN / None / False."""
        out = values.copy()
        if out.dtype == object:
            out[~keep] = None
        elif out.dtype == np.bool_:
            out[~keep] = False
        else:
            out[~keep] = np.nan
        return out

    def _only(self, infos: dict[str, Any], rows: np.ndarray) -> dict[str, Any]:
        """The infos of ``rows`` only (the others masked out)."""
        out = {}
        for key, v in infos.items():
            out[key] = (v & rows) if key.startswith("_") else self._blank(v, rows)
        return out

    # ---- rendering sub-env 0 -----------------------------------------------------
    def _sync_env0_reset(self) -> None:
        e = self.env
        e.state = self.states[0].copy()
        e.ground = 0.0
        e.last_stride = None
        e.last_action = None
        e._start_state = e.state
        if self.render_mode == "human":
            e.render()

    def _sync_env0_step(self, start: np.ndarray, action: np.ndarray,
                        next_ground: float) -> None:
        """Record sub-env 0's stride again for drawing (the model is deterministic; the
        template env's ``ground`` is sub-env 0's ground before this step)."""
        e = self.env
        e.last_stride = self.model.stride(start, action, ground=float(next_ground) - e.ground,
                                          record=True)
        e.last_action = action.copy()
        e._start_state = start.copy()
        e.state = self.states[0].copy()
        e.ground = float(self.grounds[0])

    def render(self):
        """Sub-env 0's frame (``rgb_array``), its window (``human``), or None."""
        if self.render_mode is None:
            return None
        return self.env.render()

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()

    def __repr__(self) -> str:
        return (f"StrideVectorEnv({type(self.env).__name__}, num_envs={self.num_envs}, "
                f"autoreset_mode={self.autoreset_mode.name})")
