"""The README's Python snippets run as written: every ```python block, in order, in one
namespace (later blocks may use names from earlier ones), from a scratch directory so
that nothing relies on the repository being the working directory. A block whose first
line is ``# needs: EXTRA[, EXTRA ...]`` (train, opt, cluster) is skipped when one of
those extras is not installed; an unknown extra name fails the test, so that a typo
cannot skip a block silently."""
from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from slip_envs._extras import has

README = Path(__file__).resolve().parents[1] / "README.md"
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
_NEEDS = re.compile(r"#\s*needs:\s*(.+)")
#: extra -> the modules whose presence means it is installed (pyproject's extras)
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "train": ("torch", "stable_baselines3"),
    "opt": ("casadi",),
    "cluster": ("distributed",),
}


def _blocks() -> list[str]:
    return _BLOCK.findall(README.read_text(encoding="utf-8"))


def _needs(code: str) -> list[str]:
    """The extras a block's first line asks for ([] if it asks for none)."""
    first = code.splitlines()[0] if code.strip() else ""
    m = _NEEDS.match(first.strip())
    if m is None:
        return []
    names = [n.strip() for n in m.group(1).split(",") if n.strip()]
    unknown = [n for n in names if n not in EXTRA_MODULES]
    assert not unknown, f"README block asks for unknown extras {unknown}: {first!r}"
    return names


def _installed(extra: str) -> bool:
    return all(has(module) for module in EXTRA_MODULES[extra])


def test_needs_line_is_read():
    assert _needs("# needs: train\nimport torch\n") == ["train"]
    assert _needs("# needs: opt, cluster\nx = 1\n") == ["opt", "cluster"]
    assert _needs("import numpy\n# needs: train\n") == []


def test_readme_has_python_snippets():
    assert len(_blocks()) >= 2


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": "__readme__"}
    ran = 0
    for i, code in enumerate(_blocks()):
        if not all(_installed(extra) for extra in _needs(code)):
            continue
        try:
            exec(compile(code, f"README.md python block {i}", "exec"), namespace)
        except Exception as exc:  # noqa: BLE001 - report which block broke
            pytest.fail(f"README python block {i} raised {type(exc).__name__}: {exc}\n{code}")
        ran += 1
    assert ran >= 2
    assert os.getcwd() == str(tmp_path)
