"""The bus layer: key scheme, codecs, the tolerant Inbox, loopback-only sessions, a real pub/sub roundtrip."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from dexray.cluster.bus import (
    Hub,
    Inbox,
    Outbox,
    key,
    loopback_endpoint,
    open_session,
    rig_keys,
    session_config,
)
from dexray.cluster.codecs import (
    Command,
    EncoderState,
    MalformedMessage,
    MotorStatus,
    codec_for_encoding,
    codec_for_schema,
)
from dexray.cluster.errors import UserError


def test_key_scheme_validates_parts():
    assert key("pendubot", "plant", "state") == "dexray/pendubot/plant/state"
    assert rig_keys("pendubot") == "dexray/pendubot/**"
    for bad in ("", "a/b", "*", "**", "a b", "$x", "é"):
        with pytest.raises(ValueError):
            key("pendubot", bad, "state")


def test_codec_roundtrip_and_schema():
    codec = EncoderState.codec
    msg = EncoderState(seq=7, stamp_ns=123, theta1=0.5, theta2=-0.25, dtheta1=1.0, dtheta2=-2.0)
    assert codec.decode(codec.encode(msg)) == msg
    schema = json.loads(codec.schema_bytes)
    assert schema["title"] == "dexray.pendubot.EncoderState"
    assert schema["required"] == ["seq", "stamp_ns", "theta1", "theta2", "dtheta1", "dtheta2"]
    assert schema["properties"]["seq"]["type"] == "integer"
    assert schema["properties"]["theta1"]["type"] == "number"
    assert "rad" in schema["properties"]["theta1"]["description"]
    assert schema["additionalProperties"] is False
    assert json.loads(MotorStatus.codec.schema_bytes)["properties"]["watchdog_tripped"]["type"] == "boolean"
    assert codec_for_schema("dexray.pendubot.Command") is Command.codec
    assert codec_for_encoding("application/json;dexray.pendubot.Command") is Command.codec
    assert codec_for_encoding("text/plain") is None
    with pytest.raises(ValueError):  # NaN is not JSON; it must not reach the bus or the MCAP
        codec.encode(EncoderState(seq=0, stamp_ns=0, theta1=math.nan, theta2=0, dtheta1=0, dtheta2=0))


@pytest.mark.parametrize(
    "payload",
    [
        b"\xff\xfe not utf8",
        b"{not json",
        b"[1, 2, 3]",
        b'{"seq": 1, "stamp_ns": 2, "theta1": 0, "theta2": 0, "dtheta1": 0}',  # missing field
        b'{"seq": 1, "stamp_ns": 2, "theta1": 0, "theta2": 0, "dtheta1": 0, "dtheta2": 0, "x": 1}',  # extra
        b'{"seq": 1, "stamp_ns": 2, "theta1": "0", "theta2": 0, "dtheta1": 0, "dtheta2": 0}',  # str for float
        b'{"seq": 1.5, "stamp_ns": 2, "theta1": 0, "theta2": 0, "dtheta1": 0, "dtheta2": 0}',  # float seq
        b'{"seq": true, "stamp_ns": 2, "theta1": 0, "theta2": 0, "dtheta1": 0, "dtheta2": 0}',  # bool seq
        b'{"seq": 1, "stamp_ns": 2, "theta1": NaN, "theta2": 0, "dtheta1": 0, "dtheta2": 0}',  # non-finite
        b'{"seq": -1, "stamp_ns": 2, "theta1": 0, "theta2": 0, "dtheta1": 0, "dtheta2": 0}',  # negative seq
    ],
)
def test_decoder_rejects_malformed(payload):
    with pytest.raises(MalformedMessage):
        EncoderState.codec.decode(payload)


def _state(seq: int) -> bytes:
    return EncoderState.codec.encode(EncoderState(seq, 1, 0.0, 0.0, 0.0, 0.0))


def test_inbox_counts_and_drops_without_raising():
    seen = []

    def handler(msg, _recv):
        seen.append(msg.seq)
        if msg.seq == 2:
            raise RuntimeError("handler bug")

    inbox = Inbox(EncoderState.codec, handler)
    for payload in (_state(0), _state(1), b"garbage", _state(1), _state(0), _state(2), _state(5)):
        inbox.feed(payload, "dexray/r/plant/state")
    inbox.feed(_state(0), "dexray/r/other/state")  # another publisher has its own sequence
    assert seen == [0, 1, 2, 5, 0]
    assert inbox.stats() == {
        "received": 8,
        "accepted": 5,
        "malformed": 1,
        "out_of_order": 2,
        "lost": 2,
        "handler_errors": 1,
    }
    assert "handler bug" in inbox.first_error
    assert inbox.take()[0].seq == 0 and inbox.take() is None


def test_sessions_are_loopback_only():
    endpoint = loopback_endpoint(0)
    assert endpoint.startswith("tcp/127.0.0.1:") and int(endpoint.rsplit(":", 1)[1]) > 0
    hub = session_config(endpoint, "hub")
    node = session_config(endpoint, "node")
    assert json.loads(hub.get_json("listen/endpoints")) == [endpoint]
    assert json.loads(node.get_json("listen/endpoints")) == []
    assert json.loads(node.get_json("connect/endpoints")) == [endpoint]
    for cfg in (hub, node):
        assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
        assert json.loads(cfg.get_json("scouting/gossip/enabled")) is False
    with pytest.raises(UserError, match="not on loopback"):
        session_config("tcp/0.0.0.0:7447", "hub")
    with pytest.raises(UserError, match="tcp/<host>:<port>"):
        session_config("udp/127.0.0.1", "node")
    with pytest.raises(UserError, match="cannot reach"):
        open_session(loopback_endpoint(0), "node")  # nothing listens there


def test_pubsub_roundtrip_over_loopback():
    with Hub() as hub:
        pub_session, sub_session = open_session(hub.endpoint), open_session(hub.endpoint)
        try:
            got = []
            inbox = Inbox(EncoderState.codec, lambda m, r: got.append((m, r))).subscribe(
                sub_session, "dexray/testrig/**"
            )
            out = Outbox(pub_session, key("testrig", "plant", "state"), EncoderState.codec, realtime=True)
            time.sleep(0.3)  # let the subscription reach the hub
            sent = [out.send(theta1=0.01 * i, theta2=0.0, dtheta1=1.0, dtheta2=-1.0) for i in range(50)]
            deadline = time.time() + 5
            while len(got) < 50 and time.time() < deadline:
                time.sleep(0.01)
        finally:
            pub_session.close()
            sub_session.close()
    assert [m.seq for m, _ in got] == list(range(50))
    assert [m for m, _ in got] == sent
    stamps = np.array([m.stamp_ns for m, _ in got])
    assert np.all(np.diff(stamps) > 0)
    latency_ms = np.array([r - m.stamp_ns for m, r in got]) / 1e6
    assert np.all(latency_ms >= 0) and np.median(latency_ms) < 50
    assert inbox.stats()["malformed"] == 0 and inbox.stats()["lost"] == 0
