"""The rerun side of a live session: sinks, the blueprint, and what is logged when.

Sinks (any together): ``--rrd FILE`` (a file), ``--serve`` (a gRPC server that buffers for a
viewer connecting later), ``--connect URL`` (a running viewer), ``--spawn`` (start one). The
blueprint: the speed timeline, the order cut against the prediction, the order map (one column
per rpm increment), sensor health and the run status. Speeds are sent in columns, one
``send_columns`` call per channel and revolution of the reference shaft, never sample by sample.
"""

from __future__ import annotations

import numpy as np

APPLICATION_ID = "torsion_live"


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
    ):
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
        self.url = None
        sinks = []
        if rrd:
            sinks.append(rr.FileSink(str(rrd)))
        if connect:
            sinks.append(rr.GrpcSink(connect))
        if spawn:
            self.rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        if serve:
            sinks.append(rr.GrpcServerSink())
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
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

    def close(self) -> None:
        for name in list(self._pending):  # the last, partial revolution
            self._send_speed(name)
        self.rec.flush()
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
