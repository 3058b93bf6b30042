# Checks before each commit: `.venv/bin/pre-commit install` once (after `pip install -e '.[dev]'`).
# Every hook is `local` and runs the project venv's own ruff and mypy (the versions pinned in
# pyproject.toml's dev extra), so a commit needs no network and no second set of tool versions.
# `ruff-format` formats the staged files only: older files are formatted as they are touched.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (mjarl/sim, mjarl/agents)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false  # the files and settings are pyproject.toml's [tool.mypy]
        files: ^mjarl/(sim|agents)/
      - id: commit-msg
        name: commit message (subject under 72 characters, blank line, body)
        entry: .githooks/commit-msg
        language: system
        stages: [commit-msg]
