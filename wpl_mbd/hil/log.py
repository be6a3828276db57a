"""The append-only run log: MCAP (``mcap`` library), unchunked, flushed after every record.

Channels (JSON messages, JSON-schema schemas, so Foxglove and ``mcap`` tools open the file):
``/wpl/sample`` (one per communication point: ``t_s``, ``wall_s``, ``values`` in the column
order of the channel's ``columns`` metadata), ``/wpl/safety`` (every safety event),
``/wpl/iteration`` (each finished iteration's summary), ``/wpl/timing`` (the loop figures at
the end). Each message is written and flushed to the OS as it happens, so a killed process
loses at most the record in flight; :func:`read_log` reads a file cut anywhere up to its last
whole record.
"""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from ..report.outputs import json_safe

CHANNELS = ("/wpl/sample", "/wpl/safety", "/wpl/iteration", "/wpl/timing")


class HilLog:
    def __init__(self, path: str | Path, columns: list[str], meta: dict) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._w = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._w.start(profile="", library="wpl-mbd hil")
        schema = self._w.register_schema("wpl/json", "jsonschema", json.dumps({"type": "object"}).encode())
        self._ch = {}
        for topic in CHANNELS:
            md = {"columns": json.dumps(columns)} if topic == "/wpl/sample" else {}
            self._ch[topic] = self._w.register_channel(topic, "json", schema, metadata=md)
        self._w.add_metadata("run", {k: json.dumps(json_safe(v)) for k, v in meta.items()})
        self._file.flush()
        self._seq = 0
        self.closed = False

    def _add(self, topic: str, payload: dict) -> None:
        now = time.time_ns()
        self._seq += 1
        self._w.add_message(
            self._ch[topic],
            log_time=now,
            publish_time=now,
            sequence=self._seq,
            data=json.dumps(json_safe(payload), separators=(",", ":")).encode(),
        )
        self._file.flush()

    def sample(self, t_s: float, wall_s: float, values: list[float]) -> None:
        self._add("/wpl/sample", {"t_s": t_s, "wall_s": wall_s, "values": values})

    def event(self, kind: str, **info) -> None:
        self._add("/wpl/safety", {"kind": kind, **info})

    def iteration(self, record) -> None:
        s = record.summary
        self._add(
            "/wpl/iteration",
            {
                "iteration": s.iteration,
                "t_start_s": record.t_start_s,
                "t_end_s": record.t_end_s,
                "waypoints": s.waypoints,
                "waypoints_star": s.waypoints_star,
                "forces": s.forces,
                "force_function_N": s.force_function_N,
                "waypoints_added": s.waypoints_added,
                "waypoints_moved": s.waypoints_moved,
                "next_waypoints": s.next_waypoints,
            },
        )

    def timing(self, figures: dict) -> None:
        self._add("/wpl/timing", figures)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._w.finish()
            self._file.close()


def read_log(path: str | Path) -> dict:
    """Everything a log holds, up to its last whole record (a killed run's file included).

    Returns ``columns``, ``samples`` (n x (2 + len(columns)): t_s, wall_s, values; a missing value
    is NaN), ``events``, ``iterations``, ``timing``, ``meta`` and ``complete`` (False when the
    file ends before the MCAP footer)."""
    channels: dict[int, str] = {}
    out: dict[str, Any] = {
        "columns": [],
        "rows": [],
        "events": [],
        "iterations": [],
        "timing": None,
        "meta": {},
        "complete": False,
    }
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    if rec.topic == "/wpl/sample":
                        out["columns"] = json.loads(rec.metadata["columns"])
                elif isinstance(rec, Message):
                    topic, data = channels.get(rec.channel_id), json.loads(rec.data)
                    if topic == "/wpl/sample":
                        out["rows"].append(
                            [data["t_s"], data["wall_s"], *[np.nan if v is None else v for v in data["values"]]]
                        )
                    elif topic == "/wpl/safety":
                        out["events"].append(data)
                    elif topic == "/wpl/iteration":
                        out["iterations"].append(data)
                    elif topic == "/wpl/timing":
                        out["timing"] = data
                elif isinstance(rec, Metadata) and rec.name == "run":
                    out["meta"] = {k: json.loads(v) for k, v in rec.metadata.items()}
                elif isinstance(rec, Footer):
                    out["complete"] = True
        except (McapError, EOFError, ValueError, KeyError, json.JSONDecodeError, struct.error):  # cut mid-record
            pass  # the file ends inside a record: everything before it stands
    n = 2 + len(out["columns"])
    out["samples"] = np.array(out.pop("rows"), dtype=float).reshape(-1, n)
    return out
