"""The README's Python snippets run as written: every ```python block, in order, in one
namespace (later blocks may use names from earlier ones), from a scratch directory so
that nothing relies on the repository being the working directory. A block whose first
line is ``# needs: train`` is skipped when the [train] extra is not installed."""
from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from slip_envs._extras import has

README = Path(__file__).resolve().parents[1] / "README.md"
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks() -> list[str]:
    return _BLOCK.findall(README.read_text(encoding="utf-8"))


def test_readme_has_python_snippets():
    assert len(_blocks()) >= 2


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": "__readme__"}
    ran = 0
    for i, code in enumerate(_blocks()):
        first = code.splitlines()[0] if code.strip() else ""
        if first.startswith("# needs: train") and not (has("torch") and has("stable_baselines3")):
            continue
        try:
            exec(compile(code, f"README.md python block {i}", "exec"), namespace)
        except Exception as exc:  # noqa: BLE001 - report which block broke
            pytest.fail(f"README python block {i} raised {type(exc).__name__}: {exc}\n{code}")
        ran += 1
    assert ran >= 2
    assert os.getcwd() == str(tmp_path)
