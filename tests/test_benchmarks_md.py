"""Every command BENCHMARKS.md shows runs: its script exists in bench/ and takes the flags shown.

A reader reproduces a figure by copying its command; a script renamed, or a flag dropped,
would leave the file telling them to run something that is not there. The commands are read
from the file's code blocks (lines that run ``python bench/<script>.py``), and each script's
own ``--help`` is asked which flags it takes.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "BENCHMARKS.md"
COMMAND = re.compile(r"^(?:\S*/)?python3?\s+(bench/[\w-]+\.py)\b(.*)$")
SCRIPT = re.compile(r"\bbench/[\w-]+\.py\b")


def code_lines(text: str) -> list[str]:
    """The lines inside the fenced code blocks of a markdown ``text``."""
    lines, inside = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            inside = not inside
        elif inside:
            lines.append(line.strip())
    return lines


def commands(text: str) -> dict[str, set[str]]:
    """Each script a code block of ``text`` runs, with every flag given to it (``--name``;
    optional ones shown as ``[--name VALUE]`` count too)."""
    found: dict[str, set[str]] = {}
    for line in code_lines(text):
        match = COMMAND.match(line)
        if match is None:
            continue
        flags = found.setdefault(match.group(1), set())
        for token in shlex.split(match.group(2).replace("[", " ").replace("]", " ")):
            if token.startswith("--"):
                flags.add(token.split("=", 1)[0])
    return found


@cache
def help_text(script: str) -> str:
    """What ``python SCRIPT --help`` prints (it must exit 0)."""
    done = subprocess.run(
        [sys.executable, script, "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, f"{script} --help: exit {done.returncode}\n{done.stderr}"
    return done.stdout


def missing_flags(script: str, flags: set[str]) -> set[str]:
    """The ``flags`` that ``script --help`` does not list."""
    text = help_text(script)
    return {flag for flag in flags if not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text)}


def test_every_script_the_file_names_is_in_bench():
    named = set(SCRIPT.findall(BENCHMARKS.read_text()))
    assert named, "BENCHMARKS.md names no bench script"
    assert {s for s in named if not (ROOT / s).is_file()} == set()


def test_every_command_the_file_shows_takes_its_flags():
    shown = commands(BENCHMARKS.read_text())
    assert len(shown) >= 8, f"expected a command per script, found {sorted(shown)}"
    wrong = {script: missing_flags(script, flags) for script, flags in shown.items()}
    assert {script: flags for script, flags in wrong.items() if flags} == {}


def test_the_check_reads_commands_and_sees_a_flag_a_script_lacks():
    text = (
        "Run:\n\n```sh\n.venv/bin/python bench/wakeup.py --seconds 2 [--periods 0.02,0.1]\n"
        "python bench/wakeup.py --json --no-such-flag=3\n```\n"
        "python bench/barrier.py --ticks 5 (outside a code block: not a command)\n"
    )
    shown = commands(text)
    assert shown == {"bench/wakeup.py": {"--seconds", "--periods", "--json", "--no-such-flag"}}
    assert missing_flags("bench/wakeup.py", shown["bench/wakeup.py"]) == {"--no-such-flag"}
