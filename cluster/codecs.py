"""Typed bus messages, declared once and used both on the Zenoh bus and as MCAP/Foxglove schemas.

A message is a frozen dataclass decorated with :func:`message`. Its first two fields are always
``seq`` (per-publisher counter, strictly increasing) and ``stamp_ns``. ``stamp_ns`` is
``time.time_ns()`` (CLOCK_REALTIME) taken when the data was produced (for a sensor: when it was
sampled, not when it was sent). Every process on one host reads the same clock, so the difference
of two stamps made in different processes is a cross-process latency; across hosts it is only as
good as their clock sync. Epoch time was chosen over the monotonic clock so that MCAP log times and
Foxglove's timeline show wall-clock time.

Payloads are compact UTF-8 JSON objects (MCAP message encoding ``json``); the schema is a JSON
Schema (MCAP schema encoding ``jsonschema``), which is what Foxglove reads for JSON channels. On the
bus the Zenoh encoding is ``application/json;<schema name>``, so a recorder can find the schema of
any channel from the samples alone.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

M = TypeVar("M")

JSON_ENCODING = "json"
JSONSCHEMA_ENCODING = "jsonschema"
BUS_ENCODING_PREFIX = "application/json;"
MAX_PAYLOAD_BYTES = 1 << 20


class MalformedMessage(ValueError):
    """A payload that does not decode to its declared message type (bad JSON, missing or wrong fields)."""


def doc(text: str, unit: str | None = None) -> Any:
    """A required dataclass field with a description (and unit) that ends up in the JSON Schema."""
    meta = {"description": f"{text} [{unit}]" if unit else text}
    return field(metadata=meta)


def _reject_constant(name: str) -> float:
    raise MalformedMessage(f"non-finite number {name} in payload")


_SCALARS: dict[type, dict[str, str]] = {
    bool: {"type": "boolean"},
    int: {"type": "integer"},
    float: {"type": "number"},
    str: {"type": "string"},
}


def _kind(tp: Any) -> tuple[str, type]:
    """('scalar', T) or ('array', T) for a supported field annotation."""
    if tp in _SCALARS:
        return "scalar", tp
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in _SCALARS:
        return "array", args[0]
    raise TypeError(f"unsupported message field type {tp!r}: use bool, int, float, str or tuple[T, ...]")


def _check_scalar(name: str, scalar: type, value: Any) -> Any:
    if scalar is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise MalformedMessage(f"field {name!r} must be a number, got {type(value).__name__}")
        return float(value)
    if scalar is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise MalformedMessage(f"field {name!r} must be an integer, got {type(value).__name__}")
    if scalar is not int and not isinstance(value, scalar):
        raise MalformedMessage(f"field {name!r} must be {scalar.__name__}, got {type(value).__name__}")
    return value


class Codec(Generic[M]):
    """Encoder, validating decoder and JSON Schema of one message dataclass."""

    def __init__(self, cls: type[M], schema_name: str):
        hints = typing.get_type_hints(cls)
        self.cls = cls
        self.schema_name = schema_name
        self.fields: dict[str, tuple[str, type]] = {}
        properties: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            kind, scalar = _kind(hints[f.name])
            self.fields[f.name] = (kind, scalar)
            prop = (
                dict(_SCALARS[scalar]) if kind == "scalar" else {"type": "array", "items": _SCALARS[scalar]}
            )
            if "description" in f.metadata:
                prop["description"] = f.metadata["description"]
            properties[f.name] = prop
        if list(self.fields)[:2] != ["seq", "stamp_ns"] or self.fields["seq"][1] is not int:
            raise TypeError(f"{cls.__name__}: the first fields must be seq: int and stamp_ns: int")
        self.json_schema = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": schema_name,
            "description": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else schema_name,
            "type": "object",
            "properties": properties,
            "required": list(properties),
            "additionalProperties": False,
        }
        self.schema_bytes = json.dumps(self.json_schema, indent=1).encode()
        self.bus_encoding = BUS_ENCODING_PREFIX + schema_name

    def encode(self, msg: M) -> bytes:
        """Compact JSON; NaN/inf are refused (they are not JSON and Foxglove cannot read them)."""
        if not isinstance(msg, self.cls):
            raise TypeError(f"{self.schema_name} codec got a {type(msg).__name__}")
        obj = {name: getattr(msg, name) for name in self.fields}
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()

    def decode(self, data: bytes | bytearray | memoryview) -> M:
        """Parse and type-check a payload; anything wrong raises :class:`MalformedMessage`."""
        if len(data) > MAX_PAYLOAD_BYTES:
            raise MalformedMessage(f"payload of {len(data)} bytes exceeds {MAX_PAYLOAD_BYTES}")
        try:
            obj = json.loads(bytes(data).decode("utf-8"), parse_constant=_reject_constant)
        except MalformedMessage:
            raise
        except (UnicodeDecodeError, ValueError, RecursionError) as e:
            raise MalformedMessage(f"{self.schema_name}: not JSON ({e})") from None
        if not isinstance(obj, dict):
            raise MalformedMessage(f"{self.schema_name}: payload is a {type(obj).__name__}, not an object")
        missing = [k for k in self.fields if k not in obj]
        extra = [k for k in obj if k not in self.fields]
        if missing or extra:
            raise MalformedMessage(f"{self.schema_name}: missing fields {missing}, unknown fields {extra}")
        values = {}
        for name, (kind, scalar) in self.fields.items():
            value = obj[name]
            if kind == "array":
                if not isinstance(value, list):
                    raise MalformedMessage(f"field {name!r} must be an array")
                values[name] = tuple(_check_scalar(name, scalar, v) for v in value)
            else:
                values[name] = _check_scalar(name, scalar, value)
        if values["seq"] < 0 or values["stamp_ns"] < 0:
            raise MalformedMessage(f"{self.schema_name}: seq and stamp_ns must be non-negative")
        return self.cls(**values)


_REGISTRY: dict[str, Codec] = {}


def message(schema_name: str):
    """Class decorator: make a frozen dataclass, attach ``cls.codec`` and register the schema by name."""

    def wrap(cls):
        cls = dataclass(frozen=True)(cls)
        if schema_name in _REGISTRY and _REGISTRY[schema_name].cls.__qualname__ != cls.__qualname__:
            raise ValueError(f"schema {schema_name!r} is already declared by {_REGISTRY[schema_name].cls}")
        cls.codec = Codec(cls, schema_name)
        _REGISTRY[schema_name] = cls.codec
        return cls

    return wrap


def codec_for_schema(schema_name: str) -> Codec | None:
    """The codec declared under ``schema_name``, or None."""
    return _REGISTRY.get(schema_name)


def codec_for_encoding(bus_encoding: str) -> Codec | None:
    """The codec named by a Zenoh encoding string ``application/json;<schema>``, or None."""
    if not bus_encoding.startswith(BUS_ENCODING_PREFIX):
        return None
    return _REGISTRY.get(bus_encoding[len(BUS_ENCODING_PREFIX) :])


# --- pendubot (seed-002) messages -------------------------------------------------------------------------


@message("dexray.pendubot.EncoderState")
class EncoderState:
    """Pendubot joint state as measured by the rig's encoders (θ1 from upward vertical, θ2 relative)."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("sampling time, time.time_ns()", "ns")
    theta1: float = doc("link-1 angle from the upward vertical, unwrapped", "rad")
    theta2: float = doc("link-2 angle relative to link 1, unwrapped", "rad")
    dtheta1: float = doc("link-1 angular velocity (filtered encoder difference)", "rad/s")
    dtheta2: float = doc("link-2 angular velocity (filtered encoder difference)", "rad/s")


@message("dexray.pendubot.Command")
class Command:
    """Controller output: the commanded link-1 angular acceleration u = θ̈1."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the command was computed, time.time_ns()", "ns")
    u: float = doc("commanded link-1 angular acceleration", "rad/s^2")
    state_seq: int = doc("seq of the EncoderState the command was computed from")
    state_stamp_ns: int = doc("stamp_ns of that EncoderState (for state-to-actuation latency)", "ns")
    target_rad: float = doc("target θ1* the controller used", "rad")
    compute_us: float = doc("controller compute time", "us")


@message("dexray.pendubot.Target")
class Target:
    """The target equilibrium as entered on the rig, in degrees (θ1* = τ, θ2* = −τ)."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the target was entered, time.time_ns()", "ns")
    degrees: float = doc("target link-1 angle τ", "deg")


@message("dexray.pendubot.Push")
class Push:
    """A disturbance: an external torque pulse on link 2 (about its joint), applied by the plant."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the push was requested, time.time_ns()", "ns")
    torque_nm: float = doc("torque on link 2 during the pulse", "N m")
    duration_s: float = doc("pulse length", "s")


@message("dexray.pendubot.MotorStatus")
class MotorStatus:
    """Drive and safety status of the plant: watchdog, motor torque, speed loop, dropped commands."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the status, time.time_ns()", "ns")
    watchdog_tripped: bool = doc("true while the command watchdog holds the motor at zero speed")
    watchdog_trips: int = doc("watchdog trips since start")
    motor_torque_nm: float = doc("motor torque on link 1 after the torque limit", "N m")
    torque_saturated: bool = doc("true when the torque limit clipped the PI output")
    speed_ref: float = doc("speed reference of the PI loop (integrated u)", "rad/s")
    speed: float = doc("link-1 speed seen by the drive", "rad/s")
    u_applied: float = doc("command currently applied (zero-order hold)", "rad/s^2")
    cmd_accepted: int = doc("commands accepted")
    cmd_malformed: int = doc("commands dropped as malformed")
    cmd_out_of_order: int = doc("commands dropped because seq did not increase")
    missed_deadlines: int = doc("plant steps started more than one period late")
