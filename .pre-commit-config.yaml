# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install` runs
# these before every commit; the suite runs the same checks (tests/test_lint.py).
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8  # as pyproject.toml's test extra
    hooks:
      - id: ruff
  - repo: https://github.com/pre-commit/mirrors-mypy
    rev: v2.5.0  # as pyproject.toml's test extra
    hooks:
      - id: mypy
        # The configuration's files (pyproject.toml, [tool.mypy]), not the staged ones.
        pass_filenames: false
        additional_dependencies: ["numpy>=1.26"]
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v4.6.0
    hooks:
      - id: check-yaml
      - id: check-toml
      - id: end-of-file-fixer
        exclude: '\.(ipynb|npz)$'
      - id: trailing-whitespace
        exclude: '\.(ipynb|npz)$'
