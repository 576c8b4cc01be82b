"""Optional dependencies: one place that says which extra provides which module.

The core install (gymnasium, numpy, scipy, numba, matplotlib) runs the envs, the
models, rendering and the whole analysis package. Training needs the ``[train]``
extra, collocation the ``[opt]`` extra, Dask sweeps the ``[cluster]`` extra.
:func:`require` turns a missing module into one ImportError line that names the extra.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType
from typing import Any

#: extra -> the modules it provides (import names)
EXTRAS: dict[str, tuple[str, ...]] = {
    "train": ("stable_baselines3", "torch", "tensorboard", "tqdm", "rich"),
    "opt": ("casadi",),
    "cluster": ("distributed", "dask"),
}


def has(module: str) -> bool:
    """True if ``module`` can be imported (without importing it)."""
    if module in sys.modules:
        return sys.modules[module] is not None
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(extra: str, *modules: str, what: str = "this feature") -> None:
    """Raise ImportError (one line) unless every module of ``modules`` imports.

    ``what`` names the feature in the message, e.g. ``"slip_envs.agents.ppo"``.
    """
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ImportError(
                f"{what} needs the [{extra}] extra ({module} is missing): "
                f"pip install 'slip-envs[{extra}]'") from exc


def optional(module: str) -> ModuleType | None:
    """The module if it imports, else None (for optional niceties such as tqdm)."""
    try:
        return importlib.import_module(module)
    except ImportError:
        return None


class _TextBar:
    """A minimal progress report on stderr when tqdm is not installed."""

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, 0
        self._shown = -1

    def update(self, n: int = 1) -> None:
        self.n += n
        pct = int(100 * self.n / self.total) if self.total else 100
        if pct // 10 != self._shown // 10 or self.n >= self.total:
            self._shown = pct
            print(f"{self.desc}: {self.n}/{self.total} {self.unit} ({pct}%)",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


def progress_bar(total: int, desc: str, unit: str = "it") -> Any:
    """A tqdm bar if tqdm is installed, else a plain text report on stderr."""
    tqdm = optional("tqdm.auto")
    if tqdm is not None:
        return tqdm.tqdm(total=total, desc=desc, unit=unit)
    return _TextBar(total, desc, unit)
