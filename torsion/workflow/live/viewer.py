"""The rerun side of a live session: sinks, the blueprint, and what is logged when.

Sinks (any together): ``--rrd FILE`` (a file), ``--serve`` (a gRPC server on ``--port`` that
buffers for a viewer connecting later), ``--connect URL`` (a running viewer or gRPC server),
``--spawn`` (start the rerun viewer on ``--port``). What cannot work is said before the stream
starts (:class:`~torsion.errors.InputError`): ``--connect`` to an address where nothing listens,
``--spawn`` without a display or without the viewer binary, or a viewer that did not start;
``--serve`` on a port in use. The
blueprint: the speed timeline, the order cut against the prediction, the order map (one column
per rpm increment), sensor health and the run status. Speeds are sent in columns, one
``send_columns`` call per channel and revolution of the reference shaft, never sample by sample.
"""

from __future__ import annotations

import os
import shutil
import socket
import sys
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from torsion.errors import InputError

APPLICATION_ID = "torsion_live"
DEFAULT_PORT = 9876  # rerun's own default (viewer and gRPC server)


def _listening(host: str, port: int, timeout_s: float = 1.0) -> bool:
    """True when a TCP connection to ``host:port`` is accepted."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def grpc_address(url: str) -> tuple[str, int]:
    """Host and port of a rerun gRPC URL (``rerun+http://HOST:PORT/proxy``; rerun's default
    port 9876 when it has none)."""
    parsed = urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or parsed.path != "/proxy":
        raise InputError(
            f"--connect {url}: expected a rerun gRPC URL, rerun+http://HOST:PORT/proxy "
            "(rerun://, rerun+http:// or rerun+https://, path /proxy)"
        )
    try:
        port = parsed.port
    except ValueError as exc:
        raise InputError(f"--connect {url}: {exc}") from None
    default = 443 if parsed.scheme == "rerun+https" else DEFAULT_PORT
    return parsed.hostname or "127.0.0.1", port or default


def viewer_binary() -> str | None:
    """The rerun viewer executable: the one the rerun-sdk wheel ships (``rerun_cli/rerun``),
    else ``rerun`` on PATH."""
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).with_name("rerun")
        if bundled.is_file() and os.access(bundled, os.X_OK):
            return str(bundled)
    except ImportError:
        pass
    return shutil.which("rerun")


def spawn_problem(environ=None, platform: str | None = None) -> str | None:
    """Why ``--spawn`` cannot open a viewer window here (None when it can try): a Linux or BSD
    session with neither an X11 nor a Wayland display, or no viewer binary."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    windowed = platform.startswith(("win", "darwin", "cygwin"))
    if not windowed and not any(
        environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
    ):
        return (
            "--spawn: no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the rerun "
            "viewer cannot open its window. Use --serve and connect a viewer from a machine "
            "with a display (rerun rerun+http://THIS_HOST:9876/proxy), or --rrd FILE"
        )
    if viewer_binary() is None:
        return (
            "--spawn: the rerun viewer executable was not found (neither the rerun-sdk wheel's "
            "rerun_cli/rerun nor rerun on PATH): pip install rerun-sdk, or use --serve or --rrd"
        )
    return None


def blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="/speed", name="speed timeline"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/order_cut", name="order cut vs prediction"),
                rrb.TensorView(origin="/order_map", name="order map"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/health", name="sensor health"),
                rrb.TextLogView(origin="/status", name="run status"),
            ),
        ),
        collapse_panels=True,
    )


class LiveViewer:
    def __init__(
        self,
        rrd: str | None = None,
        serve: bool = False,
        connect: str | None = None,
        spawn: bool = False,
        *,
        port: int = DEFAULT_PORT,
        server_memory_limit: str = "1GiB",
    ):
        """``port``: of the ``serve`` gRPC server, or of the viewer ``spawn`` starts.
        ``server_memory_limit``: what the ``serve`` server buffers for viewers connecting later
        (rerun's own default; beyond it the oldest data is dropped, static data never)."""
        import rerun as rr

        self.rr = rr
        self.serving = bool(serve)
        self.url: str | None = None  # the --serve server's, for a viewer to connect to
        self.rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
        sinks = []
        if connect:
            host, at = grpc_address(connect)
            if not _listening(host, at):
                raise InputError(
                    f"--connect {connect}: nothing accepts connections at {host}:{at}; start a "
                    f"viewer or a gRPC server there first (rerun --port {at}), or use --serve"
                )
            sinks.append(rr.GrpcSink(connect))
        if spawn:
            sinks.append(self._spawn(port))
        if serve:
            if _listening("127.0.0.1", port):
                raise InputError(f"--serve: port {port} is in use; choose another with --port")
            server = rr.GrpcServerSink(port=port, server_memory_limit=server_memory_limit)
            # it listens on every interface (server.uri says 0.0.0.0): the address a viewer
            # on this machine connects to; from elsewhere, this machine's name in its place
            self.url = f"rerun+http://127.0.0.1:{port}/proxy"
            sinks.append(server)
        if rrd:
            sinks.append(rr.FileSink(str(rrd)))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self._closed = False
        self.rec.send_blueprint(blueprint())
        self._pending: dict[str, list] = {}
        self._map: dict[str, list] = {}
        for entity, color in (
            ("order_cut/prediction", [200, 120, 40]),
            ("order_cut/band_high", [200, 200, 200]),
            ("order_cut/band_low", [200, 200, 200]),
        ):
            self.rec.log(
                entity, rr.SeriesLines(colors=[color], names=[entity.split("/")[-1]]), static=True
            )

    def speed(
        self, name: str, time_s: np.ndarray, speed_rpm: np.ndarray, revolution_s: float
    ) -> int:
        """Gather speed samples; send them once a reference revolution is complete. Returns
        the number of ``send_columns`` calls made."""
        pending = self._pending.setdefault(name, [])
        pending.append((time_s, speed_rpm))
        first = pending[0][0][0] if len(pending[0][0]) else 0.0
        if time_s[-1] - first < revolution_s:
            return 0
        return self._send_speed(name)

    def _send_speed(self, name: str) -> int:
        rr = self.rr
        pending = self._pending.get(name) or []
        if not pending:
            return 0
        t = np.concatenate([p[0] for p in pending])
        v = np.concatenate([p[1] for p in pending])
        self._pending[name] = []
        self.rec.send_columns(
            f"speed/{name}",
            indexes=[rr.TimeColumn("time", duration=t)],
            columns=rr.Scalars.columns(scalars=v),
        )
        return 1

    def column(self, col, run_name: str | None) -> None:
        rr = self.rr
        self.rec.set_time("time", duration=col.time_s)
        self.rec.set_time("engine_rpm", sequence=round(col.rpm))
        for name, cuts in col.cut_rpm.items():
            for order, value in cuts.items():
                self.rec.log(f"order_cut/{name}/order_{order:g}", rr.Scalars(value))
        for name, amplitude in col.amplitude_rpm.items():
            columns = self._map.setdefault(name, [])
            columns.append(amplitude)
            if len(columns) > 400:
                del columns[0]
            image = np.array(columns, dtype=np.float32).T
            self.rec.log(f"order_map/{name}", rr.Tensor(image, dim_names=["order", "increment"]))

    def reset_map(self) -> None:
        self._map = {}

    def prediction(self, rpm: np.ndarray, amplitude: np.ndarray, band: float) -> None:
        rr = self.rr
        index = [rr.TimeColumn("engine_rpm", sequence=np.round(rpm).astype(np.int64))]
        for entity, values in (
            ("order_cut/prediction", amplitude),
            ("order_cut/band_high", amplitude * (1 + band)),
            ("order_cut/band_low", amplitude * (1 - band)),
        ):
            self.rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

    def health(self, time_s: float, values: dict) -> None:
        self.rec.set_time("time", duration=time_s)
        for key, value in values.items():
            self.rec.log(f"health/{key}", self.rr.Scalars(float(value)))

    def status(self, time_s: float, text: str, warn: bool = False) -> None:
        rr = self.rr
        self.rec.set_time("time", duration=time_s)
        level = rr.TextLogLevel.WARN if warn else rr.TextLogLevel.INFO
        self.rec.log("status", rr.TextLog(text, level=level))

    def _spawn(self, port: int):
        """Start the rerun viewer on ``port`` and return the sink that streams to it; an
        :class:`InputError` when it cannot open a window here or did not start."""
        rr = self.rr
        problem = spawn_problem()
        if problem:
            raise InputError(problem)
        if not _listening("127.0.0.1", port):  # a viewer already there is used as it is
            rr.spawn(port=port, connect=False, executable_path=viewer_binary(), recording=self.rec)
            if not _listening("127.0.0.1", port):
                raise InputError(
                    f"--spawn: the rerun viewer did not start listening on port {port} (its "
                    "own message is above: a display it cannot open, a GPU driver it lacks); "
                    "use --serve and connect a viewer from elsewhere, or --rrd FILE"
                )
        return rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy")

    def close(self) -> None:
        """Send what waits and flush every sink. A ``serve`` server keeps serving what it holds
        to viewers connecting later until :meth:`shutdown`; the other sinks are closed."""
        for name in list(self._pending):  # the last, partial revolution
            self._send_speed(name)
        try:
            self.rec.flush(timeout_sec=30.0)
        finally:
            if not self.serving:
                self.shutdown()

    def shutdown(self) -> None:
        """Close every sink (the ``serve`` server stops; a file gets its footer)."""
        if not self._closed:
            self._closed = True
            self.rec.disconnect()


def recording_rows(path) -> dict[str, int]:
    """Rows logged per entity (static ones left out) of a written recording: what a test or the
    benchmark checks the recording holds (e.g. the prediction overlay)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows
