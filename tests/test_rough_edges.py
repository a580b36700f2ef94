"""Issue 12's rough edges, found by trying the tools as a new user would, each held here.

Every test runs the command a user types, as a process. Cost: the Ctrl-C tries take
about 2 s each (they stop the processes while starting and while running), the one
scenario flown without --work-dir about 5 s; the rest are refusals that end before
anything starts, a second or two each.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SQUARE = REPO / "configs" / "scenarios" / "square.toml"
pytestmark = pytest.mark.timeout(120)


def run(module: str, *args: str, env: dict[str, str] | None = None,
        timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:  # fmt: skip
    return subprocess.run(
        [sys.executable, "-m", module, *args], cwd=REPO, capture_output=True, text=True,
        timeout=timeout_s, env=env,
    )  # fmt: skip


def one_line_error(proc: subprocess.CompletedProcess[str], prog: str) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), proc.stderr
    return lines[0].split(": error: ", 1)[1]


def free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("after_s", [0.2, 0.8, 2.0, 4.0])
def test_ctrl_c_on_make_run_stops_both_without_a_traceback(after_s: float, tmp_path: Path) -> None:
    """`make run` is `python -m sitl.run` in a terminal: Ctrl-C is SIGINT to its whole
    process group, at any moment (here while the children still import, and running)."""
    sim_port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.run", "--sim-port", str(sim_port),
         "--gcs", f"udpout:127.0.0.1:{free_port()}", "--log-dir", str(tmp_path)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    time.sleep(after_s)  # the moment of the Ctrl-C: nothing to wait for, any instant will do
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert proc.returncode in (0, 130), err
    if proc.returncode == 0:
        assert "python -m sitl.run: stopped (simulator" in err
    # Neither child is left running (each had a process group of its own).
    assert running_with(f"127.0.0.1:{sim_port}") == []


def running_with(text: str) -> list[int]:
    """The processes whose command line holds `text` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def test_scenario_params_out_of_range_are_refused_before_anything_starts(tmp_path: Path) -> None:
    bad = tmp_path / "bad_params.toml"
    bad.write_text(SQUARE.read_text(encoding="utf-8") + "\n[params]\nWP_RADIUS = 99.0\n",
                   encoding="utf-8")  # fmt: skip
    work = tmp_path / "work"
    reason = one_line_error(
        run("sitl.scenario", str(bad), "--json", "--work-dir", str(work)), "python -m sitl.scenario"
    )
    assert reason == f"{bad}: [params] WP_RADIUS=99.0: WP_RADIUS: 99 outside [0.2, 50] m"
    assert not work.exists()  # refused before the run's folder, the processes, anything
    reason = one_line_error(run("sitl.scenario", str(SQUARE), "--param", "WP_SPEED=50"),
                            "python -m sitl.scenario")  # fmt: skip
    assert reason == "--param WP_SPEED=50: WP_SPEED: 50 outside [0.1, 10] m/s"
    reason = one_line_error(run("sitl.scenario", str(SQUARE), "--param", "NOPE=1"),
                            "python -m sitl.scenario")  # fmt: skip
    assert reason == "--param NOPE=1: NOPE: no such parameter"


def test_scenario_plot_into_a_missing_folder_is_refused_before_the_run(tmp_path: Path) -> None:
    reason = one_line_error(
        run("sitl.scenario", str(SQUARE), "--plot", str(tmp_path / "nope" / "track.png")),
        "python -m sitl.scenario",
    )
    assert reason.endswith(f"folder {tmp_path / 'nope'} does not exist")
    reason = one_line_error(run("sitl.scenario", str(SQUARE), "--plot", str(tmp_path)),
                            "python -m sitl.scenario")  # fmt: skip
    assert "is a folder" in reason


def test_a_scenario_without_work_dir_leaves_nothing_in_the_temporary_folder(
    tmp_path: Path,
) -> None:
    short = tmp_path / "short.toml"
    short.write_text(
        "seed = 3\nduration_s = 25.0\nauto_start_s = 5.0\n"
        "[[mission]]\nnorth_m = 10.0\neast_m = 0.0\n",
        encoding="utf-8",
    )
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    plot = tmp_path / "track.png"
    env = dict(os.environ, TMPDIR=str(scratch))
    proc = run("sitl.scenario", str(short), "--json", "--plot", str(plot), env=env)
    assert proc.returncode == 0, proc.stderr
    import json

    result = json.loads(proc.stdout)
    assert result["waypoints_reached"] == 1 and result["tlog"] is None
    assert result["truth_csv"] is None and result["plot"] == str(plot)
    assert plot.stat().st_size > 0  # drawn from the truth before the folder went
    assert list(scratch.iterdir()) == []


def test_sitl_run_with_a_bad_scenario_says_why_and_never_says_running(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = -1\n", encoding="utf-8")
    proc = run("sitl.run", "--scenario", str(bad), "--sim-port", str(free_port()))
    reason = one_line_error(proc, "python -m sitl.run")
    assert reason == f"--scenario: {bad}: seed: must be a non-negative integer, got -1"
    assert "running" not in proc.stderr + proc.stdout
    missing = run("sitl.run", "--scenario", str(tmp_path / "none.toml"))
    assert one_line_error(missing, "python -m sitl.run").endswith("none.toml: no such file")


def test_sitl_warm_help_helps_and_compiles_nothing() -> None:
    started = time.monotonic()
    proc = run("sitl.warm", "--help")
    assert proc.returncode == 0
    assert proc.stdout.startswith("usage: python -m sitl.warm")
    assert "compiled" not in proc.stderr
    assert time.monotonic() - started < 10.0  # no numba: well under the seconds it compiles
    assert one_line_error(run("sitl.warm", "--now"), "python -m sitl.warm").startswith(
        "unrecognized arguments"
    )


def test_params_update_readme_into_a_missing_or_foreign_file_is_one_line(tmp_path: Path) -> None:
    prog = "python -m autopilot.params"
    assert one_line_error(run("autopilot.params", "--update-readme", "/nope.md"), prog) == (
        "/nope.md: no such file"
    )
    foreign = tmp_path / "notes.md"
    foreign.write_text("no markers here\n", encoding="utf-8")
    assert "no table markers" in one_line_error(
        run("autopilot.params", "--update-readme", str(foreign)), prog
    )
    assert foreign.read_text(encoding="utf-8") == "no markers here\n"


def test_params_check_judges_values_as_the_autopilot_takes_them() -> None:
    ok = run("autopilot.params", "--check", "WP_SPEED=2", "fs_action=1")
    assert ok.returncode == 0 and ok.stderr == ""
    prog = "python -m autopilot.params"
    assert one_line_error(run("autopilot.params", "--check", "WP_SPEED=2", "CTRL_TS=x"), prog) == (
        "CTRL_TS=x: 'x' is not a number"
    )


def test_an_invalid_jetpilot_sysid_names_the_variable() -> None:
    """Done on main before this issue's work: held here with the other rough edges."""
    env = dict(os.environ, JETPILOT_SYSID="300")
    proc = run("autopilot", "--log-dir", "/tmp", env=env)
    assert one_line_error(proc, "python -m autopilot") == "JETPILOT_SYSID: must be <= 255, got 300"
