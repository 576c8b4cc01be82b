"""Source rules of issue 10 that a reader relies on: analysis/ and agents/ take the Model
protocol (never ``model: Any``) and find optional abilities through the protocols of
slip_envs.models.base (never by a class-name string)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for d in ("analysis", "agents") for p in (ROOT / d).rglob("*.py"))


def test_the_scan_sees_the_sources():
    names = {p.relative_to(ROOT).as_posix() for p in SOURCES}
    assert {"analysis/linearize.py", "agents/baselines.py"} <= names


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_models_are_typed_by_the_protocol(path):
    """No parameter named model/models is annotated Any (or Optional[Any])."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            for a in args:
                if a.arg in ("model", "models") and a.annotation is not None:
                    if re.fullmatch(r"(Any|Any \| None|Optional\[Any\])", ast.unparse(a.annotation)):
                        bad.append(f"{path.name}:{node.lineno} {node.name}({a.arg}: "
                                   f"{ast.unparse(a.annotation)})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_dispatch_by_class_name(path):
    """``type(x).__name__`` may appear in messages, never in a comparison."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            text = ast.unparse(node)
            if "__name__" in text and "__main__" not in text:
                bad.append(f"{path.name}:{node.lineno} {text}")
    assert not bad, "\n".join(bad)
