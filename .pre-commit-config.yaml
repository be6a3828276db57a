# The checks .ci/run makes, on each commit (pre-commit install). Local hooks: the tools come from the
# project's environment (pip install -c requirements/lock.txt -e '.[lint]'), the same versions CI uses.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the whole package, as configured in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types_or: [python, pyi]
