"""`--to URL`: a log streamed to a pymavlink ground station over real UDP, in its own timing.

Three runs of the real command against a listener in this process (about 8 s):
the log's timing at --speed 4 (record stamps, then a compressed log paced by the
vehicle clock), nothing of the recorded ground station's or the simulator's
echoed, requests answered from the log, and Ctrl-C stopping a --loop cleanly.
"""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil
from replay_logs import PARAM_NAME, PARAM_VALUE, MadeLog, write_session

from sitl.launch import free_udp_port

ROOT = Path(__file__).resolve().parent.parent
SPEED = 4.0
TIMING_TOLERANCE = 0.05  # of the expected span, as the issue asks
Received = list[tuple[float, object]]


def _replay(log: Path, port: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot.replay", str(log), "--to", f"udpout:127.0.0.1:{port}",
         "--json", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _listen(
    port: int,
    process: subprocess.Popen[str],
    on_first_heartbeat: Callable[[mavutil.mavfile], None] | None = None,
    until: Callable[[Received], bool] | None = None,
    deadline_s: float = 30.0,
) -> Received:
    """Everything that arrives until the replay exits (or `until` says enough)."""
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
    )
    got: Received = []
    asked = on_first_heartbeat is None
    deadline = time.monotonic() + deadline_s
    try:
        while time.monotonic() < deadline:
            msg = conn.recv_match(blocking=True, timeout=0.1)
            now = time.monotonic()
            if msg is None:
                if process.poll() is not None:
                    break
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if not asked and msg.get_type() == "HEARTBEAT":
                asked = True
                on_first_heartbeat(conn)  # type: ignore[misc]
            got.append((now, msg))
            if until is not None and until(got):
                break
    finally:
        conn.close()
    return got


def _finish(process: subprocess.Popen[str]) -> tuple[dict[str, object], str]:
    out, err = process.communicate(timeout=20)
    assert process.returncode == 0, err
    assert "Traceback" not in err
    return json.loads(out), err


def _check_timing(got: Received, clock_speed: float) -> None:
    """The ATTITUDEs arrive at their time_boot_ms / SPEED after the first, within 5 %.

    Within 5 % of the span: from the first to the last (the rate), and for the median
    packet (the shape). A single packet held up by a busy machine is the scheduler's,
    not the pacing's, so the worst one is reported but not judged.
    """
    attitudes = [(t, m.time_boot_ms) for t, m in got if m.get_type() == "ATTITUDE"]
    assert len(attitudes) > 50
    t0, boot0 = attitudes[0]
    span = (attitudes[-1][1] - boot0) / 1000.0 / clock_speed
    late = sorted(abs((t - t0) - (ms - boot0) / 1000.0 / clock_speed) for t, ms in attitudes)
    assert abs((attitudes[-1][0] - t0) / span - 1.0) <= TIMING_TOLERANCE
    median = late[len(late) // 2]
    assert median <= TIMING_TOLERANCE * span, f"median {median:.3f} s, worst {late[-1]:.3f} s"


def _sources_and_types(got: Received) -> tuple[set[int], set[str]]:
    return {m.get_srcSystem() for _t, m in got}, {m.get_type() for _t, m in got}


def test_stream_keeps_the_logs_timing_and_echoes_nothing_of_the_ground_stations(
    tmp_path: Path,
) -> None:
    made: MadeLog = write_session(tmp_path / "live.tlog", duration_s=6.0)
    port = free_udp_port()
    process = _replay(made.path, port, "--speed", str(SPEED))
    got = _listen(port, process)
    summary, err = _finish(process)
    stream = summary["stream"]
    assert isinstance(stream, dict) and stream["clock"] == "records" and not stream["stopped"]
    assert "paced by the record stamps" in err
    sources, types = _sources_and_types(got)
    assert sources == {1}  # the recorded station (255) is not echoed back
    assert types == made.vehicle_types  # nor its replies (PARAM_VALUE...), nor the HIL link
    assert stream["sent"] == len(got)
    _check_timing(got, SPEED)
    # Renumbered as they went: a ground station counts no loss for the packets left out.
    seqs = [m.get_seq() for _t, m in got]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))


def test_a_compressed_log_is_paced_by_the_vehicle_clock_and_requests_are_answered(
    tmp_path: Path,
) -> None:
    made = write_session(tmp_path / "fast.tlog", duration_s=6.0, compress=20.0)
    port = free_udp_port()
    process = _replay(made.path, port, "--speed", str(SPEED))

    def ask(conn: mavutil.mavfile) -> None:
        conn.mav.param_request_list_send(1, 1)
        conn.mav.param_set_send(1, 1, PARAM_NAME.encode(), 9.0, 9)
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
        conn.mav.mission_request_list_send(1, 1)

    got = _listen(port, process, on_first_heartbeat=ask)
    summary, err = _finish(process)
    assert summary["stream"]["clock"] == "vehicle"  # type: ignore[index]
    assert "paced by the vehicle clock (time_boot_ms)" in err and "compressed 20.0x" in err
    _check_timing(got, SPEED)
    params = [m for _t, m in got if m.get_type() == "PARAM_VALUE"]
    assert len(params) == 2  # the list, and the set echoed with the logged value
    for p in params:
        assert (p.param_id, p.param_count, p.param_index) == (PARAM_NAME, 1, 0)
        assert p.param_value == pytest.approx(PARAM_VALUE)
    acks = [m for _t, m in got if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(400, mavutil.mavlink.MAV_RESULT_DENIED)]
    counts = [m for _t, m in got if m.get_type() == "MISSION_COUNT"]
    assert [c.count for c in counts] == [2]  # the mission the log's upload carried
    texts = [m.text for _t, m in got if m.get_type() == "STATUSTEXT"]
    assert "replay: a recording, it cannot be changed" in texts


def test_ctrl_c_stops_a_looping_stream_cleanly(tmp_path: Path) -> None:
    made = write_session(tmp_path / "loop.tlog", duration_s=2.0)
    port = free_udp_port()
    process = _replay(made.path, port, "--loop", "--speed", "2")
    got = _listen(port, process, until=lambda g: len(g) >= 20)
    assert got, "nothing arrived"
    process.send_signal(signal.SIGINT)
    summary, err = _finish(process)
    stream = summary["stream"]
    assert isinstance(stream, dict) and stream["stopped"] is True
    assert "stopped:" in err.splitlines()[-1]


def test_mavproxy_shows_the_replayed_vehicle(tmp_path: Path) -> None:
    """The real MAVProxy as the ground station: it detects the vehicle, its mode, its texts."""
    made = write_session(tmp_path / "session.tlog", duration_s=3.0)
    port = free_udp_port()
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    station = subprocess.Popen(
        [sys.executable, "-u", str(mavproxy), f"--master=udpin:127.0.0.1:{port}",
         "--non-interactive", f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
    )  # fmt: skip
    lines: list[str] = []
    assert station.stdout is not None
    reading = threading.Thread(target=lambda: lines.extend(station.stdout), daemon=True)
    reading.start()

    def wait_for(text: str) -> None:
        deadline = time.monotonic() + 60.0
        while not any(text in line for line in list(lines)):
            assert time.monotonic() < deadline, f"MAVProxy never said {text!r}: {lines}"
            time.sleep(0.05)

    try:
        wait_for("Waiting for heartbeat")
        _finish(_replay(made.path, port, "--speed", "2"))
        wait_for("AP: Armed")  # printed as it arrives; the stream may end first
    finally:
        station.terminate()
        station.wait(timeout=20)
        reading.join(timeout=5)
    text = "".join(lines)
    assert "Detected vehicle 1:1" in text
    assert "Mode HOLD" in text
    assert "AP: Armed" in text  # the vehicle's STATUSTEXT, streamed


def test_a_listening_tcp_url_starts_when_the_station_connects(tmp_path: Path) -> None:
    made = write_session(tmp_path / "session.tlog", duration_s=2.0)
    port = free_udp_port()  # free for UDP, and as good a guess as any for TCP
    process = subprocess.Popen(
        [sys.executable, "-m", "autopilot.replay", str(made.path), "--to",
         f"tcpin:127.0.0.1:{port}", "--speed", "4", "--json"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 30.0
    while True:  # connect once the replay listens (it has read the log by then)
        try:
            conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", retries=0)
            break
        except OSError:
            assert time.monotonic() < deadline and process.poll() is None, "no listener"
            time.sleep(0.1)
    got = []
    try:
        while time.monotonic() < deadline:
            msg = conn.recv_match(blocking=True, timeout=0.2)
            if msg is None and process.poll() is not None:
                break
            if msg is not None:
                got.append(msg)
    finally:
        conn.close()
    summary, err = _finish(process)
    assert "waiting for a ground station" in err
    attitudes = [m.time_boot_ms for m in got if m.get_type() == "ATTITUDE"]
    assert attitudes[0] == 0 and attitudes[-1] == 2000  # the whole log, from its start
    assert summary["stream"]["link_dropped"] == 0  # type: ignore[index]
