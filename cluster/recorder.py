"""Record every channel of a rig to MCAP (JSON + JSON Schema, readable by Foxglove) and read it back.

The recorder subscribes to ``dexray/<rig>/**``. Zenoh's callback only queues the sample; a writer
thread decodes and writes, so a slow disk or chunk compression never stalls the bus. A channel is
created the first time its key is seen, with the schema named by the sample's encoding
(``application/json;<schema>``). The file is written as ``OUT.mcap.partial`` and renamed to
``OUT.mcap`` on close, so a crash leaves no half-written file under the final name.

MCAP fields: ``log_time`` = receive time at the recorder, ``publish_time`` = the message's
``stamp_ns``, ``sequence`` = its ``seq`` (truncated to 32 bits, as MCAP stores it).
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from dexray.cluster.bus import rig_keys
from dexray.cluster.codecs import JSON_ENCODING, JSONSCHEMA_ENCODING, MalformedMessage, codec_for_encoding
from dexray.cluster.errors import UserError

_STOP = object()


class McapRecorder:
    """``with McapRecorder(session, "pendubot", "out.mcap") as rec: ...``; ``rec.stats()`` counts."""

    def __init__(self, session: zenoh.Session, rig: str, out_path: str | os.PathLike) -> None:
        self.path = Path(out_path)
        self._tmp = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self._tmp, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="dexray")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.messages = self.malformed = self.unknown_schema = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._drain, name=f"mcap-{rig}", daemon=True)
        self._thread.start()
        self._sub = session.declare_subscriber(rig_keys(rig), self._on_sample)
        self._closed = False

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._queue.put(
            (str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes(), time.time_ns())
        )

    def _channel(self, topic: str, encoding: str) -> int | None:
        if topic in self._channels:
            return self._channels[topic]
        codec = codec_for_encoding(encoding)
        if codec is None:
            return None
        if codec.schema_name not in self._schemas:
            self._schemas[codec.schema_name] = self._writer.register_schema(
                codec.schema_name, JSONSCHEMA_ENCODING, codec.schema_bytes
            )
        self._channels[topic] = self._writer.register_channel(
            topic, JSON_ENCODING, self._schemas[codec.schema_name]
        )
        return self._channels[topic]

    def _write(self, topic: str, encoding: str, payload: bytes, recv_ns: int) -> None:
        codec = codec_for_encoding(encoding)
        if codec is None:
            self.unknown_schema += 1
            return
        try:
            msg = codec.decode(payload)
        except MalformedMessage:
            self.malformed += 1  # never write a payload Foxglove could not parse under this schema
            return
        channel = self._channel(topic, encoding)
        self._writer.add_message(
            channel, log_time=recv_ns, data=payload, publish_time=msg.stamp_ns, sequence=msg.seq & 0xFFFFFFFF
        )
        self.messages += 1

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            self._write(*item)

    def stats(self) -> dict[str, int]:
        return {
            "messages": self.messages,
            "channels": len(self._channels),
            "malformed": self.malformed,
            "unknown_schema": self.unknown_schema,
        }

    def close(self, keep: bool = True) -> Path | None:
        """Stop recording, finish the file and rename it into place (or delete it if ``keep`` is False)."""
        if self._closed:
            return self.path if keep else None
        self._closed = True
        self._sub.undeclare()
        self._queue.put(_STOP)
        self._thread.join()
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        if not keep:
            self._tmp.unlink(missing_ok=True)
            return None
        os.replace(self._tmp, self.path)
        return self.path

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type, *_exc) -> None:
        self.close(keep=exc_type is None)


def list_channels(path: str | os.PathLike) -> dict[str, dict]:
    """``{topic: {"schema": name, "schema_encoding", "message_encoding", "messages"}}`` of an MCAP file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no MCAP file at {path}")
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None:
        raise UserError(f"{path} has no MCAP summary (was the recording closed?)")
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    out = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = {
            "schema": schema.name if schema else None,
            "schema_encoding": schema.encoding if schema else None,
            "message_encoding": ch.message_encoding,
            "messages": counts.get(cid, 0),
        }
    return out


def read_channel(path: str | os.PathLike, topic: str) -> dict[str, np.ndarray]:
    """Load one channel as numpy arrays, one per message field, plus ``log_time_ns``, in log-time order."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no MCAP file at {path}")
    rows: list[dict] = []
    log_times: list[int] = []
    with open(path, "rb") as f:
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=[topic]):
            rows.append(json.loads(msg.data))
            log_times.append(msg.log_time)
    if not rows:
        raise UserError(f"{path} has no messages on {topic!r}")
    out = {name: np.asarray([r[name] for r in rows]) for name in rows[0]}
    out["log_time_ns"] = np.asarray(log_times, dtype=np.int64)
    return out
