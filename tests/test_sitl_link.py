"""`python -m sitl` as a real process against a minimal pymavlink peer over real UDP."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from sitl.config import load_boat_config

ROOT = Path(__file__).resolve().parents[1]
WAIT_S = 10.0  # bound on every wait for the simulator
pytestmark = pytest.mark.timeout(60)


@dataclass
class Received:
    sensor_times: list[int]
    types: list[str]
    raw: bytes


class Peer:
    """Listens like the autopilot does (udpin) and answers frames with pymavlink."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(WAIT_S)
        self.port = self.sock.getsockname()[1]
        self.mav = dialect.MAVLink(None, 1, 191)
        self.addr: tuple[str, int] | None = None

    def receive(self) -> Received:
        data, self.addr = self.sock.recvfrom(65536)
        parser = dialect.MAVLink(None)
        msgs = parser.parse_buffer(data) or []
        times = [m.time_usec for m in msgs if m.get_type() == "HIL_SENSOR"]
        return Received(times, [m.get_type() for m in msgs], data)

    def answer(self, time_usec: int, controls: list[float] | None = None) -> None:
        controls = controls if controls is not None else [0.5, 0.2, 0.0]
        msg = dialect.MAVLink_hil_actuator_controls_message(
            time_usec, controls + [0.0] * (16 - len(controls)), 0, 1
        )
        assert self.addr is not None
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def close(self) -> None:
        self.sock.close()


def start_sitl(*args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "sitl", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )


def finish(proc: subprocess.Popen[str]) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=WAIT_S)
    return proc.returncode, out, err


def summary(out: str) -> dict[str, float]:
    (line,) = [ln for ln in out.splitlines() if ln.startswith("sitl: frames=")]
    return {k: float(v) for k, v in (part.split("=") for part in line.split()[1:])}


def run_answering(
    peer: Peer, *args: str, frames: int, on_frame: Callable[[int, Received], bool] | None = None
) -> tuple[list[Received], tuple[int, str, str]]:
    """Answer every frame (unless on_frame says no) until the simulator has sent `frames`."""
    proc = start_sitl("--connect", f"udpout:127.0.0.1:{peer.port}", *args)
    got: list[Received] = []
    try:
        while len(got) < frames:
            frame = peer.receive()
            got.append(frame)
            if on_frame is None or on_frame(len(got) - 1, frame):
                peer.answer(frame.sensor_times[-1])
        return got, finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=WAIT_S)


def test_lockstep_frames_are_ordered_batched_and_advance_one_frame_at_a_time():
    peer = Peer()
    got, (rc, out, err) = run_answering(peer, "--lockstep", "--duration", "0.6", frames=20)
    assert rc == 0, err
    for n, frame in enumerate(got, start=1):
        assert frame.sensor_times == [n * 30_000 - 20_000, n * 30_000 - 10_000, n * 30_000]
        sensors = [t for t in frame.types if t == "HIL_SENSOR"]
        assert frame.types[: len(sensors)] == sensors  # every HIL_SENSOR before the rest
        assert frame.types[-1] == "HIL_STATE_QUATERNION"
    assert sum("HIL_GPS" in f.types for f in got) == 3  # 5 Hz over 0.6 s
    assert sum("RPM" in f.types for f in got) == 6  # 10 Hz
    stats = summary(out)
    assert stats["frames"] == 20 and stats["sim_time_s"] == pytest.approx(0.6)
    assert stats["retries"] == 0 and stats["bad_packets"] == 0
    peer.close()


def test_a_dropped_answer_makes_the_simulator_resend_the_frame_not_skip_it():
    peer = Peer()
    dropped = {5}

    def answer_unless_dropped(i: int, frame: Received) -> bool:
        return i not in dropped

    got, (rc, out, err) = run_answering(
        peer,
        "--lockstep",
        "--duration",
        "0.3",
        "--retry-ms",
        "50",
        frames=11,
        on_frame=answer_unless_dropped,
    )
    assert rc == 0, err
    assert got[5].raw == got[6].raw  # the very same datagram again
    times = [f.sensor_times[-1] for f in got]
    assert times == [30_000 * n for n in (1, 2, 3, 4, 5, 6, 6, 7, 8, 9, 10)]
    assert summary(out)["retries"] == 1
    peer.close()


@pytest.mark.parametrize("spin_us", ["2000", "0"])
def test_lockstep_answers_caught_by_polling_or_by_sleeping_give_the_same_run(tmp_path, spin_us):
    peer = Peer()
    truth = tmp_path / f"truth-{spin_us}.csv"
    _, (rc, out, err) = run_answering(
        peer, "--lockstep", "--duration", "0.6", "--spin-us", spin_us, "--truth", str(truth),
        frames=20,
    )
    peer.close()
    assert rc == 0, err
    stats = summary(out)
    assert stats["frames"] == 20 and stats["retries"] == 0
    if spin_us == "0":
        assert stats["spin_hits"] == 0
    else:
        # A local peer answers well within 2 ms: most answers never needed a wake-up.
        assert 1 <= stats["spin_hits"] <= 20
    reference = tmp_path / "reference.csv"
    other = Peer()
    _, (rc, _out, err) = run_answering(
        other, "--lockstep", "--duration", "0.6", "--spin-us", "0", "--truth", str(reference),
        frames=20,
    )
    other.close()
    assert rc == 0, err
    assert truth.read_text() == reference.read_text()


def test_before_the_peer_answers_the_first_frame_is_resent_until_it_does():
    peer = Peer()

    def late_start(i: int, frame: Received) -> bool:
        return i >= 3

    got, (rc, out, err) = run_answering(
        peer, "--lockstep", "--duration", "0.09", "--retry-ms", "50", frames=6, on_frame=late_start
    )
    assert rc == 0, err
    assert all(f.raw == got[0].raw for f in got[:4])
    assert [f.sensor_times[-1] for f in got[3:]] == [30_000, 60_000, 90_000]
    assert summary(out)["retries"] == 0  # waiting for a peer to appear is not a retry
    peer.close()


def test_a_silent_peer_is_reported_and_the_simulator_exits_nonzero():
    peer = Peer()
    proc = start_sitl(
        "--connect",
        f"udpout:127.0.0.1:{peer.port}",
        "--lockstep",
        "--retry-ms",
        "50",
        "--peer-timeout",
        "0.5",
    )
    try:
        for _ in range(3):
            peer.answer(peer.receive().sensor_times[-1])
        rc, out, err = finish(proc)  # bounded: raises TimeoutExpired if it hangs
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "silent" in lines[0] and "120000" in lines[0]
    assert summary(out)["frames"] == 4
    peer.close()


def test_bad_actuator_values_are_clamped_reported_once_per_kind_and_the_run_goes_on(tmp_path):
    peer = Peer()
    proc = start_sitl(
        "--connect",
        f"udpout:127.0.0.1:{peer.port}",
        "--lockstep",
        "--duration",
        "0.3",
        "--truth",
        str(tmp_path / "truth.csv"),
    )
    try:
        for _ in range(10):
            frame = peer.receive()
            peer.sock.sendto(b"\xfd\x05garbage", peer.addr)  # a truncated foreign packet
            peer.answer(frame.sensor_times[-1], [5.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        rc, out, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 4, err  # each kind once, though every frame repeated it
    assert any("throttle 5.0" in ln and "clamped" in ln for ln in lines)
    assert any("nozzle nan" in ln for ln in lines)
    assert any("controls[7]=1.0" in ln for ln in lines)
    assert any("truncated" in ln or "cut short" in ln for ln in lines)
    assert summary(out)["bad_packets"] == 10
    rows = (tmp_path / "truth.csv").read_text().splitlines()
    rpm = float(rows[-1].split(",")[rows[0].split(",").index("rpm")])
    assert rpm > 1000.0  # full throttle (clamped from 5) spun the jets up
    peer.close()


def _truth_run(tmp_path: Path, name: str, seed: str) -> str:
    peer = Peer()
    path = tmp_path / name
    _, (rc, _out, err) = run_answering(
        peer, "--lockstep", "--duration", "0.6", "--seed", seed, "--truth", str(path), frames=20
    )
    peer.close()
    assert rc == 0, err
    return path.read_text()


def test_truth_csv_is_identical_for_the_same_seed(tmp_path):
    first = _truth_run(tmp_path, "a.csv", "7")
    second = _truth_run(tmp_path, "b.csv", "7")
    assert first == second
    lines = first.splitlines()
    assert lines[0].startswith("time_usec,")
    step_usec = load_boat_config().physics_step_usec
    assert len(lines) == 1 + 600_000 // step_usec  # a row per physics step over 0.6 s
    assert lines[1].split(",")[0] == str(step_usec)


def test_real_time_mode_paces_frames_with_the_latest_command(tmp_path):
    peer = Peer()
    truth = tmp_path / "truth.csv"
    got, (rc, out, err) = run_answering(
        peer, "--speedup", "10", "--duration", "0.6", "--truth", str(truth), frames=20
    )
    assert rc == 0, err
    rows = truth.read_text().splitlines()
    rpm = rows[0].split(",").index("rpm")
    assert float(rows[1].split(",")[rpm]) == 0.0
    assert float(rows[-1].split(",")[rpm]) > 1000.0  # the peer's throttle 0.5 was applied
    assert [f.sensor_times[-1] for f in got] == [30_000 * n for n in range(1, 21)]
    stats = summary(out)
    assert stats["frames"] == 20
    assert stats["wall_time_s"] >= 0.6 / 10 * 0.9  # a drift-free schedule, not as fast as it can
    peer.close()


def test_sigterm_stops_cleanly_with_a_summary():
    peer = Peer()
    proc = start_sitl("--connect", f"udpout:127.0.0.1:{peer.port}", "--lockstep")
    try:
        for _ in range(5):
            peer.answer(peer.receive().sensor_times[-1])
        proc.send_signal(signal.SIGTERM)
        rc, out, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0, err
    assert summary(out)["frames"] >= 5
    peer.close()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--speedup", "-1"], "--speedup"),
        (["--spin-us", "-5"], "--spin-us"),
        (["--spin-us", "1e7"], "--spin-us: must be 0..100000"),
        (["--speedup", "2", "--lockstep"], "not allowed with"),
        (["--connect", "tcp:127.0.0.1:5760"], "not usable here"),
        (["--connect", "udpout:nowhere"], "expected udpin"),
        (["--config", "/nonexistent/boat.toml"], "no such file"),
        (["--seed", "x"], "invalid int"),
        (["--no-such-flag"], "unrecognized arguments"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, fragment):
    proc = start_sitl(*args)
    rc, _out, err = finish(proc)
    assert rc == 2
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err


def test_an_invalid_scenario_or_unbindable_port_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('seed = 1\n[[faults]]\nkind = "engine_fire"\nstart_s = 1.0\nduration_s = 1.0\n')
    rc, _out, err = finish(start_sitl("--scenario", str(bad)))
    assert rc == 2 and err.count("\n") == 1 and "faults[0].kind" in err
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    rc, _out, err = finish(start_sitl("--connect", f"udpin:127.0.0.1:{port}"))
    holder.close()
    assert rc == 2 and err.count("\n") == 1 and "cannot bind" in err


def test_a_scenario_sets_seed_duration_and_home(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        "seed = 3\nduration_s = 0.09\n[home]\nlat_deg = 10.0\nlon_deg = 20.0\n"
        "[[mission]]\nnorth_m = 5.0\neast_m = 0.0\n[environment]\ncurrent_speed_mps = 0.2\n"
    )
    peer = Peer()
    got, (rc, out, err) = run_answering(peer, "--lockstep", "--scenario", str(scenario), frames=3)
    assert rc == 0, err
    msgs = dialect.MAVLink(None).parse_buffer(got[-1].raw) or []
    truth = next(m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION")
    assert abs(truth.lat * 1e-7 - 10.0) < 1e-3 and abs(truth.lon * 1e-7 - 20.0) < 1e-3
    assert summary(out)["sim_time_s"] == pytest.approx(0.09)
    peer.close()


def test_stale_answers_do_not_keep_a_lockstep_wait_alive():
    """A peer that only ever answers old frames is reported, not waited on forever."""
    peer = Peer()
    proc = start_sitl(
        "--connect",
        f"udpout:127.0.0.1:{peer.port}",
        "--lockstep",
        "--peer-timeout",
        "1",
        "--retry-ms",
        "50",
    )
    try:
        first = peer.receive()
        peer.answer(first.sensor_times[-1])
        stale = first.sensor_times[-1]
        peer.sock.settimeout(0.5)  # resends come every 50 ms while the simulator waits
        replies = 0
        while proc.poll() is None and replies < 200:
            try:
                peer.receive()  # the second frame and its resends
            except TimeoutError:
                break
            peer.answer(stale)  # answers, but to the frame before
            replies += 1
        rc, _out, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
    assert rc == 1
    assert "silent" in err and "waiting for time_usec" in err
    assert replies < 100  # it gave up after about a second of 50 ms resends
