"""MCAP recording: every channel with its JSON Schema, readable by the mcap reader, atomic on close."""

from __future__ import annotations

import json
import time

import pytest
from mcap.reader import make_reader

from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.cluster.bus import Hub, Outbox, open_session
from dexray.cluster.codecs import Command, EncoderState, MotorStatus, Push, Target
from dexray.cluster.errors import UserError
from dexray.cluster.recorder import McapRecorder, list_channels, read_channel


def _wait_for(pred, timeout_s=5.0):
    deadline = time.time() + timeout_s
    while not pred() and time.time() < deadline:
        time.sleep(0.02)


@pytest.fixture(scope="module")
def hub():
    with Hub() as h:
        yield h


def test_records_every_channel_with_schema(hub, tmp_path):
    keys = PendubotKeys("rec")
    out_path = tmp_path / "run.mcap"
    rec_session, pub_session = open_session(hub.endpoint), open_session(hub.endpoint)
    try:
        rec = McapRecorder(rec_session, "rec", out_path)
        time.sleep(0.3)
        pubs = {
            keys.state: Outbox(pub_session, keys.state, EncoderState.codec),
            keys.command: Outbox(pub_session, keys.command, Command.codec),
            keys.target: Outbox(pub_session, keys.target, Target.codec),
            keys.push: Outbox(pub_session, keys.push, Push.codec),
            keys.status: Outbox(pub_session, keys.status, MotorStatus.codec),
        }
        for i in range(20):
            pubs[keys.state].send(theta1=0.1 * i, theta2=-0.1 * i, dtheta1=1.0, dtheta2=2.0)
        pubs[keys.command].send(u=12.5, state_seq=3, state_stamp_ns=5, target_rad=0.0, compute_us=50.0)
        pubs[keys.target].send(degrees=-30.0)
        pubs[keys.push].send(torque_nm=0.1, duration_s=0.05)
        pubs[keys.status].send(
            watchdog_tripped=True,
            watchdog_trips=1,
            motor_torque_nm=0.0,
            torque_saturated=False,
            speed_ref=0.0,
            speed=0.0,
            u_applied=0.0,
            cmd_accepted=1,
            cmd_malformed=2,
            cmd_out_of_order=3,
            missed_deadlines=0,
        )
        pub_session.put(keys.command, b"{broken", encoding="application/json;dexray.pendubot.Command")
        pub_session.put("dexray/otherrig/plant/state", b"{}")  # another rig: not this recording
        _wait_for(lambda: rec.stats()["messages"] + rec.stats()["malformed"] >= 25)
        assert not out_path.exists()  # still being written, under the temporary name
        stats = rec.stats()
        assert rec.close() == out_path
    finally:
        rec_session.close()
        pub_session.close()
    assert stats == {"messages": 24, "channels": 5, "malformed": 1, "unknown_schema": 0}
    assert out_path.exists() and not (tmp_path / "run.mcap.partial").exists()

    with open(out_path, "rb") as f:  # the plain mcap reader, as Foxglove would read it
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == {keys.state, keys.command, keys.target, keys.push, keys.status}
        for ch in topics.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        messages = list(reader.iter_messages(topics=[keys.command]))
        assert len(messages) == 1
        _schema, _channel, message = messages[0]
        assert json.loads(message.data)["u"] == 12.5

    channels = list_channels(out_path)
    assert channels[keys.state]["schema"] == "dexray.pendubot.EncoderState"
    assert channels[keys.state]["messages"] == 20
    state = read_channel(out_path, keys.state)
    assert list(state["seq"]) == list(range(20))
    assert state["theta1"][-1] == pytest.approx(1.9)
    assert (state["log_time_ns"] >= state["stamp_ns"]).all()
    with pytest.raises(UserError):
        read_channel(out_path, "dexray/rec/nothing/here")


def test_failed_recording_leaves_no_file(hub, tmp_path):
    out_path = tmp_path / "failed.mcap"
    session = open_session(hub.endpoint)
    try:
        with pytest.raises(RuntimeError), McapRecorder(session, "rec", out_path):
            raise RuntimeError("the run failed")
    finally:
        session.close()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UserError):
        list_channels(out_path)
