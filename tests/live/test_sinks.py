"""The rerun sinks a user streams to: ``--connect URL`` (a running gRPC server), ``--serve`` (a
server a viewer connects to later) and ``--spawn`` (a viewer window, on a machine that has none).

The far side is the rerun-sdk wheel's own binary, headless: ``rerun --save FILE --port P``
receives what SDKs send and streams it to disk; ``rerun URL --save FILE`` connects to a server as a
viewer does and streams what it serves to disk. What arrives is compared, entity by entity, with
the ``--rrd`` file the same session wrote. Every process a test starts is killed by its fixture
(its whole process group), and the ports are checked closed after.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from .conftest import SAMPLE, sample_sensors

LOG = SAMPLE / "logs" / "g10_empty_wot.mcap"


def _binary() -> str:
    from torsion.workflow.live.viewer import viewer_binary

    found = viewer_binary()
    if found is None:
        pytest.skip("the rerun viewer binary is absent (rerun-sdk's rerun_cli/rerun, rerun)")
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    from torsion.workflow.live.viewer import _listening

    return _listening("127.0.0.1", port, 0.5)


def _wait(condition, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"waited {timeout_s:.0f} s for {what}")
        time.sleep(0.1)


def _settled(path: Path, timeout_s: float = 60.0) -> None:
    """Wait until ``path`` exists and has not grown for 1.5 s (the stream has all arrived)."""
    sizes: list[int] = []

    def still() -> bool:
        sizes.append(path.stat().st_size if path.exists() else -1)
        return len(sizes) > 15 and sizes[-1] > 0 and len(set(sizes[-15:])) == 1

    _wait(still, timeout_s, f"{path.name} to stop growing")


class _Processes:
    """Processes a test starts, each in its own group, all killed at the end."""

    def __init__(self, home: Path):
        self.env = {**os.environ, "HOME": str(home)}  # rerun keeps its state in HOME
        self.started: list[subprocess.Popen] = []

    def start(self, command, **options) -> subprocess.Popen:
        process = subprocess.Popen(
            [str(c) for c in command], env=self.env, start_new_session=True, **options
        )
        self.started.append(process)
        return process

    def kill(self, process: subprocess.Popen) -> None:
        if process.poll() is None:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        process.wait(timeout=30)

    def close(self) -> None:
        for process in self.started:
            self.kill(process)
            for stream in (process.stdout, process.stderr):
                if stream is not None:
                    stream.close()


@pytest.fixture
def processes(tmp_path):
    started = _Processes(tmp_path)
    yield started
    started.close()


@pytest.fixture
def receiver(tmp_path, processes):
    """A headless rerun gRPC server on a free port that streams what it receives to a file:
    (url, file, process)."""
    binary = _binary()
    port = _free_port()
    received = tmp_path / "received.rrd"
    process = processes.start(
        [binary, "--save", received, "--port", port],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _wait(lambda: _listening(port) or process.poll() is not None, 60, "the rerun server")
    assert process.poll() is None, "the rerun server ended at once"
    yield f"rerun+http://127.0.0.1:{port}/proxy", received, process
    processes.kill(process)
    assert not _listening(port), f"port {port} still open after the test"


def _rows(path: Path) -> dict:
    import warnings

    from torsion.workflow.live.viewer import recording_rows

    with warnings.catch_warnings():  # a streamed file has no footer: read by a whole scan
        warnings.simplefilter("ignore")
        return recording_rows(path)


def _replay(tmp_path, viewer):
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    session = LiveSession(
        [ReplaySource(LOG, rate=None)],
        LiveSettings(sensors=sample_sensors(), update_s=0.5),
        clock=ManualClock(),
        viewer=viewer,
    )
    return session.run()


def test_connect_streams_the_recording_to_a_running_server(tmp_path, receiver, processes):
    """--connect URL with --rrd: the server receives, entity by entity, the rows the file
    holds: the speed columns, the order map and cut, health and status."""
    from torsion.workflow.live.viewer import LiveViewer

    url, received, process = receiver
    summary = _replay(tmp_path, LiveViewer(str(tmp_path / "local.rrd"), connect=url))
    assert summary["warnings"] == []
    _settled(received)
    processes.kill(process)  # the file is complete when the server stops writing it
    local, got = _rows(tmp_path / "local.rrd"), _rows(received)
    assert got == local
    assert got["/order_map/flywheel"] == summary["order_columns"] > 30
    from torsion.ingest.testlog import read_testlog

    edges = read_testlog(LOG).edges["flywheel"].edge_times_s
    # every speed sample between the first and the last edge, at 2048 Hz
    assert got["/speed/flywheel"] == pytest.approx((edges[-1] - edges[0]) * 2048, abs=4)


def test_connect_to_an_address_where_nothing_listens_is_refused_at_once(tmp_path):
    """Nothing is sent, no gRPC retry for seconds: the message names the option, the address
    and what to start there."""
    from torsion.errors import InputError
    from torsion.workflow.live.viewer import LiveViewer

    port = _free_port()
    start = time.monotonic()
    with pytest.raises(InputError, match=rf"--connect .*nothing accepts connections at .*:{port}"):
        LiveViewer(connect=f"rerun+http://127.0.0.1:{port}/proxy")
    assert time.monotonic() - start < 5.0
    with pytest.raises(InputError, match="expected a rerun gRPC URL"):
        LiveViewer(connect=f"http://127.0.0.1:{port}")


def _live(processes, tmp_path, *options) -> subprocess.Popen:
    return processes.start(
        [sys.executable, "-m", "torsion.cli.main", "live", "--replay", LOG, "--rate", "max"]
        + [str(o) for o in options],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )


def _lines_until(process: subprocess.Popen, marker: str, timeout_s: float) -> list[str]:
    """The process's output lines up to the one holding ``marker`` (killed after timeout_s)."""
    lines: list[str] = []
    found = threading.Event()

    def read() -> None:
        for line in process.stdout:
            lines.append(line)
            if marker in line:
                found.set()
                return

    threading.Thread(target=read, daemon=True).start()
    if not found.wait(timeout_s):
        os.killpg(process.pid, signal.SIGKILL)
        raise AssertionError(f"no {marker!r} in {timeout_s:.0f} s: {''.join(lines)}")
    return lines


def test_serve_keeps_the_recording_for_a_viewer_connecting_after_the_replay(tmp_path, processes):
    """torsion live --serve: the server's address is printed; after the replay's end it keeps
    serving; a viewer connecting then gets every row the --rrd file holds; SIGTERM ends it
    (exit 0, summary written, port closed)."""
    binary = _binary()
    port = _free_port()
    live = _live(
        processes,
        tmp_path,
        "--serve",
        "--port",
        port,
        "--rrd",
        tmp_path / "local.rrd",
        "--summary",
        tmp_path / "s.json",
    )
    lines = _lines_until(live, "still serving", 180)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    assert any(f"serving the recording at {url}" in line for line in lines), lines
    summary = json.loads((tmp_path / "s.json").read_text())  # written at the stream's end
    viewer = processes.start(
        [binary, url, "--save", tmp_path / "viewer.rrd", "--port", _free_port()],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _settled(tmp_path / "viewer.rrd")
    processes.kill(viewer)
    assert live.poll() is None  # still serving
    live.send_signal(signal.SIGTERM)
    _, err = live.communicate(timeout=60)
    assert live.returncode == 0, err
    assert not _listening(port)
    local, got = _rows(tmp_path / "local.rrd"), _rows(tmp_path / "viewer.rrd")
    assert got == local
    assert got["/order_cut/flywheel/order_3"] == summary["order_columns"] > 30


def test_serve_on_a_port_in_use_says_so(tmp_path):
    from torsion.errors import InputError
    from torsion.workflow.live.viewer import LiveViewer

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(InputError, match=rf"--serve: port {port} is in use.*--port"):
            LiveViewer(serve=True, port=port)


def _rerun_processes(port: int) -> list[int]:
    """Pids of processes whose command line names ``port`` (a viewer --spawn started)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"rerun" in b" ".join(argv) and str(port).encode() in argv:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11/Wayland displays: Linux")
def test_spawn_without_a_display_says_so_before_the_stream_starts(tmp_path, processes):
    """What a user gets on a headless machine: exit 2 at once, one line naming --spawn, the
    unset DISPLAY and what to use instead; nothing saved, no viewer left behind."""
    _binary()
    port = _free_port()
    processes.env = {
        k: v for k, v in processes.env.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")
    }
    live = _live(processes, tmp_path, "--spawn", "--port", port, "--save", tmp_path / "x.mcap")
    _, err = live.communicate(timeout=120)
    assert live.returncode == 2, err
    assert "--spawn: no display here (DISPLAY and WAYLAND_DISPLAY are unset)" in err
    assert "--serve" in err and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()
    assert _rerun_processes(port) == [] and not _listening(port)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11 displays: Linux")
def test_spawn_with_a_display_the_viewer_cannot_open_says_so(tmp_path, processes):
    """DISPLAY names an X server that is not there: the viewer binary is started, fails to
    open its window and ends; the command says the viewer did not start (exit 2), and leaves
    no viewer process or open port behind."""
    _binary()
    port = _free_port()
    processes.env = {**processes.env, "DISPLAY": ":93"}
    processes.env.pop("WAYLAND_DISPLAY", None)
    if Path("/tmp/.X11-unix/X93").exists():
        pytest.skip("an X server runs on display :93")
    live = _live(processes, tmp_path, "--spawn", "--port", port)
    try:
        _, err = live.communicate(timeout=120)
    finally:
        for pid in _rerun_processes(port):  # a viewer left behind is killed, and fails the test
            os.kill(pid, signal.SIGKILL)
    assert live.returncode == 2, err
    assert f"--spawn: the rerun viewer did not start listening on port {port}" in err
    assert "Traceback" not in err
    _wait(lambda: not _rerun_processes(port), 10, "the failed viewer to end")
    assert not _listening(port)
