"""The tree stays `ruff check` and `ruff format` clean (the style the project promises).

Only the Python files git tracks are linted, so a virtual environment or scratch folder of any
name inside the checkout (``.venv2/``, ``env/``) never fails the suite.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def tracked_python_files() -> list[str]:
    """The ``*.py`` files git tracks in the checkout (skips the test outside a git checkout)."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: nothing tells the project's files from others")
    listed = subprocess.run(
        [git, "ls-files", "-z", "--", "*.py"], cwd=ROOT, capture_output=True, check=True
    )
    files = [f for f in listed.stdout.decode().split("\0") if f and (ROOT / f).exists()]
    assert files, "git tracks no Python file"
    return files


def _ruff(*args: str) -> subprocess.CompletedProcess:
    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(exe).exists():
        pytest.fail("ruff is not installed: it is part of the test extra")
    files = tracked_python_files()
    return subprocess.run(
        [exe, *args, "--force-exclude", "--", *files],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )


def test_ruff_check_is_clean() -> None:
    result = _ruff("check", "--output-format", "concise")
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_is_clean() -> None:
    result = _ruff("format", "--check")
    assert result.returncode == 0, result.stdout + result.stderr


def test_an_untracked_environment_inside_the_checkout_is_not_linted() -> None:
    folder = Path(tempfile.mkdtemp(prefix="env-", dir=ROOT))  # like a user's own venv
    try:
        (folder / "site.py").write_text("import os,sys\nx=1;y = 2\n")  # fails check and format
        for args in (("check",), ("format", "--check")):
            result = _ruff(*args)
            assert result.returncode == 0, result.stdout + result.stderr
    finally:
        shutil.rmtree(folder)
