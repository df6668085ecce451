# The checks .ci/run makes before the tests, on each commit:
#   pip install pre-commit && pre-commit install
# ruff and ruff-format as in CI; mypy runs the installed one (pip install -e '.[dev]')
# so it sees the real dependencies and the [tool.mypy] scope in pyproject.toml.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
      - id: ruff-format
  - repo: local
    hooks:
      - id: mypy
        name: mypy
        entry: mypy
        language: system
        types: [python]
        # the scope is pyproject's [tool.mypy] files, not the staged files
        pass_filenames: false
