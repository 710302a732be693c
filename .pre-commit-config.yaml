# The checks of .ci/run before each commit (`pip install pre-commit && pre-commit install`).
# Local hooks: they use the ruff and pyright that `pip install -e ".[test]"` installed, the
# versions pinned in pyproject.toml, so that the hook and CI never disagree.
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: pyright
        name: pyright
        entry: pyright
        language: system
        types: [python]
        pass_filenames: false
