"""The solution as streams: ``nav`` (everything), and ``nav_fix`` / ``nav_odom`` for ROS 2 tools.

A filter run (``gins.nav.filters.run``) hands its solution to a *sink* as it is made: ``write(key,
chunk)`` for each chunk of rows of the forward (``FORWARD``) or smoothed (``NAV``) solution,
``finish(key, name, meta)`` when one is complete (``name``: the stream it is, ``nav`` or
``forward``; ``meta``: the run's metadata, the ``nav`` entry of the log's metadata) and
``table(name, df, meta)`` for a small table (the dives). ``MemorySink`` keeps them in memory;
``ParquetSink`` writes ``<name>.parquet`` files as the chunks come, in row groups.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from gins import earth, frames
from gins.io.frame import Frame
from gins.io.streams import Log

if TYPE_CHECKING:   # pandas is imported where a DataFrame is made
    import pandas as pd

FORWARD, NAV = "forward-pass", "smoothed"


def columns_of(table) -> dict[str, np.ndarray]:
    """A chunk handed to a sink (a DataFrame, or a mapping of column name to 1-D array, as
    ``gins.nav.filters.solution_columns`` makes it) as its columns' arrays, in order."""
    if isinstance(table, dict):
        return {c: np.asarray(v) for c, v in table.items()}
    return {c: table[c].to_numpy() for c in table.columns}


class MemorySink:
    """The solution's streams collected in memory: ``frames[name]``."""

    def __init__(self) -> None:
        self._parts: dict[str, list[dict[str, np.ndarray]]] = {}
        self.frames: dict[str, pd.DataFrame] = {}

    def write(self, key: str, df) -> None:
        """Keep a chunk (a DataFrame or a mapping of column arrays) of stream ``key``."""
        self._parts.setdefault(key, []).append(columns_of(df))

    def finish(self, key: str, name: str, meta: dict) -> None:
        import pandas as pd

        parts = self._parts.pop(key, [])
        cols = parts[0] if len(parts) == 1 else {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}
        self.frames[name] = pd.DataFrame(cols)

    def table(self, name: str, df: pd.DataFrame | Frame, meta: dict) -> None:
        self.frames[name] = df.to_pandas() if isinstance(df, Frame) else df


class ParquetSink:
    """The solution's streams as ``<name>.parquet`` files in ``folder`` (an atomic output's
    temporary folder), written in row groups as the chunks come."""

    def __init__(self, folder):
        from pathlib import Path

        self.folder = Path(folder)
        self._open: dict = {}

    def write(self, key: str, df) -> None:
        """Write a chunk (a DataFrame or a mapping of column arrays) of stream ``key``."""
        from gins.io.parquet import StreamWriter

        if key not in self._open:
            self._open[key] = StreamWriter(self.folder / f".{key}.parquet.part", frame_id="map")
        self._open[key].write(df)

    def finish(self, key: str, name: str, meta: dict) -> None:
        w = self._open.pop(key)
        w.close(name, {"nav": json.dumps(meta, default=float)})
        w.path.rename(self.folder / f"{name}.parquet")

    def table(self, name: str, df: pd.DataFrame | Frame, meta: dict) -> None:
        from gins.io.parquet import write_stream

        if name == "dives":   # stamped at each dive's start
            df = Frame({"t": df["t_start"].to_numpy(), **{c: df[c].to_numpy() for c in df.columns}})
        write_stream(self.folder / f"{name}.parquet", name, df, {}, {"nav": json.dumps(meta, default=float)})

    def close(self) -> None:
        for w in self._open.values():
            w.abort()
        self._open = {}


def solution_log(nav: pd.DataFrame, meta: dict, ros_views: bool = False, forward: pd.DataFrame | None = None,
                 dives: pd.DataFrame | None = None, fixes: pd.DataFrame | None = None) -> Log:
    """A Log holding the solution (``nav``; the filter's own ``forward`` beside a smoothed one; the
    per-dive table ``dives``, stamped at each dive's start); with ``ros_views`` also /nav/fix and
    /nav/odom."""
    import pandas as pd

    lg = Log()
    lg.add("nav", nav, frame_id="map")
    if forward is not None:
        lg.add("forward", forward, frame_id="map")
    if dives is not None and len(dives):
        lg.add("dives", pd.concat([pd.DataFrame({"t": dives["t_start"].to_numpy()}), dives], axis=1))
    if fixes is not None and len(fixes):
        lg.add("fixes", fixes.reset_index(drop=True))
    lg.meta["nav"] = json.dumps(meta, default=float)
    if ros_views:
        lg.add("nav_fix", pd.DataFrame({"t": nav["t"], "lat": nav["lat"], "lon": nav["lon"], "alt": nav["alt"],
                                        "fix": np.zeros(len(nav), np.int8),
                                        "h_std": np.hypot(nav["lat_std"], nav["lon_std"]) / np.sqrt(2),
                                        "v_std": nav["alt_std"]}), frame_id="map")
        lat, lon, h = np.radians(nav["lat"].to_numpy()), np.radians(nav["lon"].to_numpy()), nav["alt"].to_numpy()
        enu = earth.lla_to_enu(lat, lon, h, lat[0], lon[0], h[0])
        q = frames.euler_to_quat(*(np.radians(nav[c].to_numpy()) for c in ("heading", "pitch", "roll")))
        C = frames.quat_to_dcm(q)
        v_b = np.einsum("nji,nj->ni", C, nav[["v_e", "v_n", "v_u"]].to_numpy())
        lg.add("nav_odom", pd.DataFrame({"t": nav["t"], "x": enu[:, 0], "y": enu[:, 1], "z": enu[:, 2],
                                         "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
                                         "vx": v_b[:, 0], "vy": v_b[:, 1], "vz": v_b[:, 2]}), frame_id="map")
    return lg
