"""Every subcommand fails like a tool: one line naming the problem, the README's exit code, no
traceback (unless --debug). Real ``hil`` subprocesses against real situations: nothing listening,
a port held by a real socket or a real Zenoh router, a non-MCAP and a truncated file, numbers out
of range, and a TLS router of the secure profile refusing a wrong password or an untrusted CA."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from hil_testkit import DEMO, REPO, hil_argv, pick_port

from runtime import transport
from runtime.config import load

sys.path.append(str(Path(__file__).parents[1] / "security"))
from tls_kit import make_secrets

EXIT_FAIL, EXIT_CONFIG, EXIT_NETWORK = 1, 2, 4
CONNECT_TIMEOUT_S = "1"
"""HIL_CONNECT_TIMEOUT for these runs, so that each "no router" case takes a second."""
SECURE = REPO / "configs" / "secure" / "waypoints_current.yaml"


def hil(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """``hil ARGS`` run to the end, with a short connect timeout."""
    return subprocess.run(
        [*hil_argv(), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
        env={**os.environ, "HIL_CONNECT_TIMEOUT": CONNECT_TIMEOUT_S, **env},
    )


def all_of(cases: dict[str, tuple], cwd: Path) -> dict[str, subprocess.CompletedProcess]:
    """Run every case's ``hil`` command, a few at a time (they mostly wait on timeouts)."""
    with ThreadPoolExecutor(4) as pool:
        futures = {name: pool.submit(hil, *case[0], cwd=cwd) for name, case in cases.items()}
        return {name: future.result() for name, future in futures.items()}


def assert_fails_like_a_tool(
    name: str, done: subprocess.CompletedProcess, code: int, *needles: str
) -> None:
    """No traceback, the exit code, and exactly one line of stderr holding every needle."""
    out = done.stdout + done.stderr
    assert "Traceback" not in out, f"{name}: {out}"
    assert done.returncode == code, f"{name}: exit {done.returncode}, want {code}: {out}"
    hits = [line for line in out.splitlines() if all(n in line for n in needles)]
    assert len(hits) == 1, f"{name}: no single line with {needles}: {out}"


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    """A short demo run recorded in-process (no Zenoh)."""
    folder = tmp_path_factory.mktemp("run")
    path = folder / "demo.mcap"
    done = hil("sim", str(DEMO), "--duration", "1", "--record", str(path), "--quiet", cwd=folder)
    assert done.returncode == 0, done.stdout + done.stderr
    return path


def test_no_router_anywhere_the_tools_look(run_file, tmp_path):
    nowhere = f"tcp/127.0.0.1:{pick_port()}"
    at = ("--connect", nowhere)
    cases = {
        "topics": (("topics", *at),),
        "echo": (("echo", "nav/state", *at),),
        "arm": (("arm", *at),),
        "estop": (("estop", *at),),
        "fault": (("fault", "sensors", "off", "--target", "position", *at),),
        "record": (("record", str(DEMO), "--out", str(tmp_path / "r.mcap"), *at),),
        "node": (("node", "source", "--config", str(DEMO), *at),),
        "replay": (("replay", str(run_file), "--rate", "0", *at),),
    }
    for name, done in all_of(cases, tmp_path).items():
        assert_fails_like_a_tool(name, done, EXIT_NETWORK, f"no router at {nowhere}", "hil up")
    assert not (tmp_path / "r.mcap").exists()


def test_a_router_with_no_orchestrator_on_it_is_named_not_called_a_bug(tmp_path):
    endpoint = f"tcp/127.0.0.1:{pick_port()}"
    stack = tmp_path / "short.yaml"
    stack.write_text(f"extends: {DEMO}\nclock: {{start_timeout: 1}}\n")
    at = ("--connect", endpoint)
    recorded, free = tmp_path / "short.mcap", f"tcp/127.0.0.1:{pick_port()}"
    made = hil("sim", str(stack), "--duration", "1", "--record", str(recorded), cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    with transport.router({"listen": [endpoint]}):  # a router, and no `hil up` behind it
        cases = {
            "node": (("node", "source", "--config", str(stack), *at),),
            "record": (("record", str(stack), "--out", str(tmp_path / "r.mcap"), *at),),
            "replay": (("replay", str(recorded), "--wait-for", "ghost", "--listen", free),),
        }
        done = all_of(cases, tmp_path)
    for name in ("node", "record"):
        assert_fails_like_a_tool(
            name, done[name], 3, "no clock from the orchestrator on hil/", "within 1 s", "running"
        )
    assert_fails_like_a_tool("replay", done["replay"], 3, "ghost did not appear within 1 s")
    assert not any("a bug" in run.stderr for run in done.values()), done


def test_a_busy_port_is_named_with_the_way_out(run_file, tmp_path):
    port = pick_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with transport.router({"listen": [endpoint]}):  # another stack's router holds the port
        up = hil(
            "up", str(DEMO), "--no-record", "--duration", "1", "--listen", endpoint, cwd=tmp_path
        )
        recorded = hil("up", str(DEMO), "--duration", "1", "--listen", endpoint, cwd=tmp_path)
    assert_fails_like_a_tool("up", up, EXIT_NETWORK, f"cannot listen on {endpoint}", "zenoh.listen")
    assert_fails_like_a_tool(
        "up, recording", recorded, EXIT_NETWORK, f"cannot listen on {endpoint}"
    )
    runs = tmp_path / "runs"
    assert not runs.exists() or not list(runs.iterdir()), "a run that never started left files"
    with socket.socket() as held:  # a plain listening socket: busy, and no Zenoh router either
        held.bind(("127.0.0.1", 0))
        held.listen()
        endpoint = f"tcp/127.0.0.1:{held.getsockname()[1]}"
        cases = {
            "replay": (("replay", str(run_file), "--listen", endpoint),),
            "echo": (("echo", "nav/state", "--connect", endpoint),),
            "foxglove": (
                (
                    "up",
                    str(DEMO),
                    "--no-record",
                    "--listen",
                    f"tcp/127.0.0.1:{pick_port()}",
                    "--foxglove",
                    str(held.getsockname()[1]),
                ),
            ),
        }
        done = all_of(cases, tmp_path)
    assert_fails_like_a_tool("replay", done["replay"], EXIT_NETWORK, f"cannot listen on {endpoint}")
    assert_fails_like_a_tool(
        "echo", done["echo"], EXIT_NETWORK, endpoint, "no Zenoh session opened"
    )
    assert_fails_like_a_tool(
        "foxglove", done["foxglove"], EXIT_NETWORK, endpoint.partition("/")[2], "already in use"
    )


def test_a_file_that_is_not_mcap_or_is_missing(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("a note, not a run\n")
    missing = tmp_path / "missing.mcap"
    cases = {}
    for command in ("check", "recover", "replay"):
        cases[f"{command} notes"] = ((command, str(notes)), f"{notes}: not an MCAP file")
        cases[f"{command} missing"] = ((command, str(missing)), f"{missing}: no such file")
    done = all_of(cases, tmp_path)
    for name, (_, needle) in cases.items():
        assert_fails_like_a_tool(name, done[name], EXIT_FAIL, needle)
    assert not (tmp_path / "notes.recovered.mcap").exists()


def test_a_truncated_file_says_so(run_file, tmp_path):
    data = run_file.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    header_only = tmp_path / "header.mcap"
    header_only.write_bytes(data[:12])
    free = f"tcp/127.0.0.1:{pick_port()}"
    replay = ("replay", "--rate", "0", "--discover", "0", "--no-clock", "--listen", free)
    cases = {
        "check": (("check", str(cut)),),
        "recover": (("recover", str(cut), "-o", str(tmp_path / "out.mcap")),),
        "replay": ((*replay[:1], str(cut), *replay[1:]),),
        "replay header": ((*replay[:1], str(header_only), *replay[1:]),),
    }
    done = {name: hil(*case[0], cwd=tmp_path) for name, case in cases.items()}
    assert_fails_like_a_tool("check", done["check"], EXIT_FAIL, "TRUNCATED")
    assert_fails_like_a_tool("recover", done["recover"], 0, f"{cut}: cut short")
    assert_fails_like_a_tool("replay", done["replay"], 0, str(cut), "read what was there")
    assert_fails_like_a_tool("replay header", done["replay header"], EXIT_FAIL, "no messages")


OUT_OF_RANGE = {
    "up --duration": ("up", str(DEMO), "--duration", "-1"),
    "sim --duration": ("sim", str(DEMO), "--duration", "0"),
    "up --seed": ("up", str(DEMO), "--seed", "-3"),
    "sim --seed": ("sim", str(DEMO), "--seed", "x"),
    "up --status-period": ("up", str(DEMO), "--status-period", "0"),
    "up --foxglove": ("up", str(DEMO), "--foxglove", "70000"),
    "topics --duration": ("topics", "--duration", "nan"),
    "echo --count": ("echo", "nav/state", "--count", "0"),
    "echo --timeout": ("echo", "nav/state", "--timeout", "-1"),
    "replay --rate": ("replay", "x.mcap", "--rate", "-1"),
    "replay --start": ("replay", "x.mcap", "--start", "-5"),
    "fault --p": ("fault", "sensors", "intermittent", "--target", "position", "--p", "2"),
    "fault --divisor": ("fault", "sensors", "slow", "--target", "position", "--divisor", "0"),
    "arm --timeout": ("arm", "--timeout", "0"),
    "estop --timeout": ("estop", "--timeout", "inf"),
}


def test_numbers_out_of_range_fail_in_the_parser(tmp_path):
    done = all_of({name: (argv,) for name, argv in OUT_OF_RANGE.items()}, tmp_path)
    for name, result in done.items():
        command, option = name.split()
        assert_fails_like_a_tool(name, result, EXIT_CONFIG, f"hil {command}: argument {option}")
        assert result.stdout == "" and len(result.stderr.splitlines()) == 1, result.stderr


@pytest.mark.slow
def test_a_refused_login_names_the_identity_and_the_file(tmp_path):
    good = make_secrets(tmp_path / "secrets")
    other = make_secrets(tmp_path / "other")
    wrong = tmp_path / "wrong-credentials"
    wrong.write_text("".join(f"{user}:not-{pw}\n" for user, pw in good.passwords.items()))
    port = pick_port()
    zsec = load(SECURE, good.overrides(port)).config["zenoh"]

    def stack(name: str, credentials: Path, ca: Path) -> str:
        """A stack file: the secure profile on ``port`` with these credentials and CA."""
        path = tmp_path / f"{name}.yaml"
        path.write_text(
            f"extends: {SECURE}\n"
            f"zenoh:\n  listen: [tls/127.0.0.1:{port}]\n  credentials: {credentials}\n"
            f"  config: {{transport: {{link: {{tls: {{root_ca_certificate: {ca}}}}}}}}}\n"
        )
        return str(path)

    node = ("node", "controller", "--config")
    cases = {
        "wrong password": ((*node, stack("wrong", wrong, good.ca)),),
        "untrusted CA": ((*node, stack("other", good.credentials, other.ca)),),
        "no CA file": ((*node, stack("none", good.credentials, tmp_path / "nowhere.pem")),),
        "recorder": (("record", stack("rec", wrong, good.ca), "--out", str(tmp_path / "r.mcap")),),
    }
    with transport.router(zsec):
        done = all_of(cases, tmp_path)
    at = f"tls/127.0.0.1:{port}"
    refused = ("refused the login of 'controller'", str(wrong))
    assert_fails_like_a_tool("wrong password", done["wrong password"], EXIT_CONFIG, at, *refused)
    assert_fails_like_a_tool(
        "untrusted CA", done["untrusted CA"], EXIT_CONFIG, at, f"not signed by the CA in {other.ca}"
    )
    assert_fails_like_a_tool(
        "no CA file", done["no CA file"], EXIT_CONFIG, f"{tmp_path / 'nowhere.pem'}: no such file"
    )
    assert_fails_like_a_tool("recorder", done["recorder"], EXIT_CONFIG, "'recorder'", str(wrong))


@pytest.mark.cores(0.5)  # three commands waiting out their connect timeouts (0.13 cores)
def test_debug_shows_the_traceback_and_nothing_else_does(tmp_path):
    nowhere = ("echo", "nav/state", "--connect", f"tcp/127.0.0.1:{pick_port()}")
    plain = hil(*nowhere, cwd=tmp_path)
    flagged = hil(*nowhere, "--debug", cwd=tmp_path)
    by_env = hil(*nowhere, cwd=tmp_path, HIL_DEBUG="1")
    assert_fails_like_a_tool("plain", plain, EXIT_NETWORK, "no router at")
    for done in (flagged, by_env):
        assert done.returncode == EXIT_NETWORK
        assert "Traceback" in done.stderr and "SessionError" in done.stderr
        assert done.stderr.rstrip().splitlines()[-1].startswith("hil: no router at")


def test_a_malformed_endpoint_is_a_usage_error(tmp_path):
    cases = {
        "echo": (("echo", "nav/state", "--connect", "localhost"),),
        "up": (("up", str(DEMO), "--no-record", "--listen", "tcp/127.0.0.1:99999"),),
    }
    done = all_of(cases, tmp_path)
    assert_fails_like_a_tool("echo", done["echo"], EXIT_CONFIG, "bad endpoint among localhost")
    assert_fails_like_a_tool("up", done["up"], EXIT_CONFIG, "bad endpoint", "invalid port")


def test_a_broken_plug_in_command_costs_only_itself(tmp_path):
    """A plug-in whose entry point does not import: one line naming it, every other command
    still there and working."""
    dist = tmp_path / "broken_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[auv_hil.commands]\nwidget = no_such_module_here:add_parser\n"
    )
    path = os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])
    done = hil("sim", str(DEMO), "--duration", "0.2", "--no-record", cwd=tmp_path, PYTHONPATH=path)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if "widget" in line]
    assert lines == [
        "hil: plug-in command 'widget' (no_such_module_here:add_parser) did not load: "
        "ModuleNotFoundError: No module named 'no_such_module_here'"
    ]
