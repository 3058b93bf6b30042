"""Dotted `mjarl.X` names in the documentation resolve (issue 22, item 6): every `mjarl.a.b` in a docstring
or comment of mjarl/, in backticks in docs/*.md and README.md, or in a comment of tasks/*.toml, names an
importable module or an attribute of one. Modules move (mjarl.core became mjarl.sim.core); the text that
names them is checked here, as the code that imports them is checked by running.

Names that are not module paths are left alone: strings in code (a JUnit class name such as
"mjarl.gate.replay", a file name such as "mjarl.exe"), and CHANGELOG.md, which names old paths on purpose.
The data packages of pyproject.toml's `package-dir` (`mjarl.assets`, `mjarl.tasks`: folders, not modules)
count as resolved."""

from __future__ import annotations

import ast
import importlib
import io
import re
import tokenize
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAME = re.compile(r"(?<![\w/.-])mjarl(?:\.[A-Za-z_]\w*)+")
BACKTICKED = re.compile(r"`([^`\n]+)`")
DATA_PACKAGES = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"])


def _python_texts(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every docstring and comment of a Python file."""
    source = path.read_text()
    texts = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                texts.append((body[0].lineno, body[0].value.value))
        elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            texts.append((node.lineno, node.value.value))  # attribute docstrings: a string right after a field
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            texts.append((tok.start[0], tok.string))
    return texts


def _markdown_texts(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every backticked span of a markdown file (inline code; fenced blocks line by line)."""
    texts = []
    fenced = False
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            texts.append((n, line))
        else:
            texts += [(n, m.group(1)) for m in BACKTICKED.finditer(line)]
    return texts


def _toml_texts(path: Path) -> list[tuple[int, str]]:
    return [(n, line) for n, line in enumerate(path.read_text().splitlines(), 1) if line.lstrip().startswith("#")]


def named() -> list[tuple[str, str]]:
    """(where, dotted name) of every mjarl.X name the scanned texts hold."""
    sources = [(p, _python_texts) for p in sorted((ROOT / "mjarl").rglob("*.py"))]
    sources += [(p, _markdown_texts) for p in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]]
    sources += [(p, _toml_texts) for p in sorted((ROOT / "tasks").glob("*.toml"))]
    found = []
    for path, texts in sources:
        for line, text in texts(path):
            for m in NAME.finditer(text):
                name = m.group(0).rstrip(".")
                if name != "mjarl.__main__":
                    found.append((f"{path.relative_to(ROOT)}:{line + text[: m.start()].count(chr(10))}", name))
    return found


def resolves(name: str) -> bool:
    """Whether `name` is an importable module, an attribute chain below one, or a data package."""
    if name in DATA_PACKAGES:
        return True
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def test_the_scan_finds_names_and_flags_a_stale_one():
    assert len(named()) > 50
    assert resolves("mjarl.sim.core") and resolves("mjarl.sim.spec.TaskSpec") and resolves("mjarl.assets")
    assert not resolves("mjarl.core") and not resolves("mjarl.sim.spec.NoSuchThing")


def test_every_dotted_mjarl_name_in_the_docs_resolves():
    stale = sorted({f"{where}: {name}" for where, name in named() if not resolves(name)})
    if stale:
        pytest.fail("names that no longer import (today's paths: mjarl.sim.core, mjarl.sim.spec, "
                    "mjarl.episodes.trace, mjarl.experiments.bench, ...):\n" + "\n".join(stale))
