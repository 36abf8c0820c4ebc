"""``hil new node`` (runtime/scaffold.py): the package it writes installs with pip into a fresh
virtual environment, its unit test passes, ``hil sim`` runs its stack file and ``hil check``
judges the run by the spec of the scenario the stack extends."""

from __future__ import annotations

import json
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from hil_testkit import run_hil

from runtime.config import shipped_specs


def test_it_writes_a_package_and_refuses_to_overwrite_it(tmp_path):
    made = run_hil("new", "node", "my_pid", "--dir", "pkg", cwd=tmp_path)
    assert made.returncode == 0, made.stdout + made.stderr
    pkg = tmp_path / "pkg"
    for rel in ("pyproject.toml", "my_pid.yaml", "my_pid/node.py", "tests/test_my_pid.py"):
        assert (pkg / rel).is_file(), rel
    assert 'my_pid = "my_pid.node:MyPid"' in (pkg / "pyproject.toml").read_text()
    assert "extends: positioning" in (pkg / "my_pid.yaml").read_text()
    before = (pkg / "my_pid" / "node.py").read_text()
    again = run_hil("new", "node", "my_pid", "--dir", "pkg", cwd=tmp_path)
    assert again.returncode == 2 and "exists already; nothing written" in again.stderr
    assert (pkg / "my_pid" / "node.py").read_text() == before


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["new", "node", "My-Pid"], "a node name is a Python package name"),
        (["new", "node", "ok", "--extends", "nowhere"], "no shipped scenario of that name"),
    ],
)
def test_a_bad_name_or_scenario_is_a_sentence_and_exit_2(tmp_path, argv, words):
    done = run_hil(*argv, cwd=tmp_path)
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert not any(tmp_path.iterdir())


def fresh_venv(folder: Path) -> Path:
    """A new virtual environment that sees this one's packages (auv-hil and its dependencies)
    through a .pth file, so that installing a package into it with ``--no-deps`` fetches
    nothing but its build backend; its python. Made without pip of its own (installing pip into
    it is 8 s of CPU): this environment's pip installs into it (``pip --python``)."""
    subprocess.run(
        [sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120
    )
    python = folder / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    ours = [sysconfig.get_paths()["purelib"], *site.getsitepackages()]
    lines = [f"import site; site.addsitedir({p!r})" for p in dict.fromkeys(ours)]
    (Path(purelib) / "auv_hil_tests_parent.pth").write_text("\n".join(lines) + "\n")
    return python


@pytest.mark.slow
def test_the_package_installs_runs_and_is_judged_in_a_fresh_venv(tmp_path):
    assert run_hil("new", "node", "my_pid", "--dir", "pkg", cwd=tmp_path).returncode == 0
    python = fresh_venv(tmp_path / "venv")
    install = subprocess.run(  # auv-hil is there already: pip fetches only the build backend
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
         "-e", "pkg"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if install.returncode != 0 and "No matching distribution found for setuptools" in (
        install.stderr
    ):
        pytest.skip("no index to fetch the build backend (setuptools) from: offline")
    assert install.returncode == 0, install.stdout + install.stderr

    def hil(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(python), "-m", "runtime.cli", *args],
            cwd=tmp_path, capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    unit = subprocess.run(
        [str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "pkg/tests"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert unit.returncode == 0, unit.stdout + unit.stderr
    sim = hil("sim", "pkg/my_pid.yaml", "--record", "run.mcap", "--quiet")
    assert sim.returncode == 0, sim.stdout + sim.stderr
    assert "my_pid: timeout at 400 s: within 1 m of the last point" in sim.stdout
    check = hil("check", "run.mcap", "--json")
    verdict = json.loads(check.stdout)
    assert check.returncode == 0, verdict["failures"]
    assert verdict["spec"] == str(shipped_specs() / "positioning.yaml")
    assert verdict["spec_reason"].startswith("the spec of the shipped scenario positioning")
    graph = verdict["figures"]["topics"]["thrusters/cmd"]
    assert graph["count"] > 9000 and graph["decode_failures"] == 0
