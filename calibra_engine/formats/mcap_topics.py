"""MCAP channels: which topics calibra can decode, and which carry the action and the state.

Used by :mod:`calibra_engine.formats.mcap` (see its module docstring for the rules).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

from mcap.reader import McapReader
from mcap.records import Channel, Schema

from calibra_engine.errors import SchemaError

__all__ = ["SUPPORTED_CDR_TYPES", "VECTOR_FIELDS", "Topic", "choose_topics", "usable_topics"]

SUPPORTED_CDR_TYPES = {"sensor_msgs/msg/JointState": "position"}
VECTOR_FIELDS = ("position", "joint_positions", "positions", "data", "values")


@dataclass(frozen=True)
class Topic:
    """A decodable channel: its topic, encoding, schema and the vector field to read."""

    name: str
    encoding: str
    schema: Schema | None
    field: str | None  # None: find the vector field in the first message

    @property
    def is_joint_state(self) -> bool:
        return self.schema is not None and self.schema.name.endswith("JointState")


def usable_topics(reader: Callable[[], McapReader]) -> tuple[dict[str, Topic], list[str]]:
    """Topics we can decode, and ``topic (encoding, schema)`` for every channel found."""
    summary = reader().get_summary()
    if summary is not None and summary.channels:
        pairs = [(summary.schemas.get(c.schema_id), c) for c in summary.channels.values()]
    else:  # no summary (or no channels repeated in it): one linear pass to find channels
        seen: dict[int, tuple[Schema | None, Channel]] = {}
        for schema, channel, _ in reader().iter_messages(log_time_order=False):
            seen.setdefault(channel.id, (schema, channel))
        pairs = list(seen.values())
    topics: dict[str, Topic] = {}
    found = []
    for schema, channel in pairs:
        schema_name = schema.name if schema is not None else "no schema"
        found.append(f"{channel.topic} ({channel.message_encoding}, {schema_name})")
        topic = _topic_for(schema, channel)
        if topic is not None:
            topics.setdefault(channel.topic, topic)
    return topics, sorted(found)


def _topic_for(schema: Schema | None, channel: Channel) -> Topic | None:
    if channel.message_encoding == "cdr":
        if schema is None or schema.encoding != "ros2msg":
            return None
        field = SUPPORTED_CDR_TYPES.get(schema.name)
        return None if field is None else Topic(channel.topic, "cdr", schema, field)
    if channel.message_encoding != "json":
        return None
    if schema is None or schema.encoding != "jsonschema" or not schema.data:
        return Topic(channel.topic, "json", schema, None)
    try:
        properties = json.loads(schema.data).get("properties", {})
    except (ValueError, AttributeError):
        return Topic(channel.topic, "json", schema, None)
    for field in VECTOR_FIELDS:
        spec = properties.get(field)
        if isinstance(spec, dict) and spec.get("type") == "array":
            return Topic(channel.topic, "json", schema, field)
    return None


def choose_topics(
    topics: dict[str, Topic],
    found: list[str],
    rel: str,
    action_key: str | None,
    state_key: str | None,
) -> tuple[Topic | None, Topic | None, list[str]]:
    action = _requested(topics, found, rel, action_key)
    if action is None and action_key is None:
        action = _first(topics, ("action", "command"), exclude=None, prefer_joint_state=False)
    state = _requested(topics, found, rel, state_key)
    if state is None and state_key is None:
        state = _first(topics, ("state", "joint"), exclude=action, prefer_joint_state=True)
    if action is None and state is None:
        cdr = ", ".join(sorted(SUPPORTED_CDR_TYPES))
        raise SchemaError(
            f"expected an action topic (name containing 'action' or 'command') or a joint-state "
            f"topic (JSON with a {'/'.join(VECTOR_FIELDS)} array, or CDR {cdr}) in {rel}; "
            f"found {found or 'no channels'}"
        )
    warnings = []
    if action is None:
        warnings.append(
            f"{rel}: no action topic (name containing 'action' or 'command'); using the joint "
            f"states on {state.name} as the action column"
        )
    return action, state, warnings


def _requested(
    topics: dict[str, Topic], found: list[str], rel: str, key: str | None
) -> Topic | None:
    if key is None or key in topics:
        return None if key is None else topics[key]
    listed = [f for f in found if f.startswith(f"{key} (")]
    if listed:
        cdr = ", ".join(sorted(SUPPORTED_CDR_TYPES))
        raise SchemaError(
            f"topic {listed[0]} in {rel} is not supported: expected JSON with an array field "
            f"({', '.join(VECTOR_FIELDS)}) or CDR {cdr}"
        )
    raise SchemaError(f"expected topic {key} in {rel}; found {found}")


def _first(
    topics: dict[str, Topic],
    words: tuple[str, ...],
    *,
    exclude: Topic | None,
    prefer_joint_state: bool,
) -> Topic | None:
    names = sorted(n for n in topics if exclude is None or n != exclude.name)
    if prefer_joint_state:
        joint_states = [n for n in names if topics[n].is_joint_state]
        if joint_states:
            return topics[joint_states[0]]
    matching = [n for n in names if any(word in n.lower() for word in words)]
    return topics[matching[0]] if matching else None
