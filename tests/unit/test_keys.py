"""common/keys.py: the key expressions of a deployment, and parsing them back."""

from __future__ import annotations

import pytest

from uavcov.common.bus import key_matches
from uavcov.common.keys import DEFAULT_NAMESPACE, UAV_TOPICS, KeySpace


def test_default_namespace_keys() -> None:
    keys = KeySpace()
    assert keys.namespace == DEFAULT_NAMESPACE == "uavcov"
    assert keys.assignment(3) == "uavcov/uav/3/assignment"
    assert keys.tour(3) == "uavcov/uav/3/tour"
    assert keys.telemetry(3) == "uavcov/uav/3/telemetry"
    assert keys.progress(12) == "uavcov/uav/12/progress"
    assert keys.command(3) == "uavcov/uav/3/command"
    assert keys.ack(3) == "uavcov/uav/3/ack"
    assert keys.capture(3) == "uavcov/uav/3/capture"
    assert keys.track(3) == "uavcov/uav/3/track"
    assert keys.alive_uav(3) == "uavcov/alive/uav/3"
    assert keys.mission() == "uavcov/ground/mission"
    assert keys.alive_ground() == "uavcov/alive/ground"
    assert keys.every_uav("telemetry") == "uavcov/uav/*/telemetry"
    assert keys.every_alive_uav() == "uavcov/alive/uav/*"


@pytest.mark.parametrize("topic", UAV_TOPICS)
def test_every_topic_round_trips_and_matches_its_wildcard(topic: str) -> None:
    keys = KeySpace("site-a/field_2.v1")
    key = keys.uav(7, topic)  # type: ignore[arg-type]
    assert key == f"site-a/field_2.v1/uav/7/{topic}"
    assert keys.parse_uav(key) == (7, topic)
    assert key_matches(keys.every_uav(topic), key)  # type: ignore[arg-type]
    others = [t for t in UAV_TOPICS if t != topic]
    assert not any(key_matches(keys.every_uav(t), key) for t in others)


def test_alive_keys_parse_and_match() -> None:
    keys = KeySpace()
    assert keys.parse_uav(keys.alive_uav(4)) == (4, "alive")
    assert key_matches(keys.every_alive_uav(), keys.alive_uav(4))
    assert not key_matches(keys.every_alive_uav(), keys.alive_ground())


@pytest.mark.parametrize("key", [
    "uavcov/ground/mission", "uavcov/alive/ground", "other/uav/1/tour", "uavcov2/uav/1/tour",
    "uavcov/uav/0/tour", "uavcov/uav/-1/tour", "uavcov/uav/x/tour", "uavcov/uav/1/unknown",
    "uavcov/uav/1/tour/extra", "uavcov/uav/tour", "uavcov/uav//tour", "uavcov/alive/uav/0",
    "uavcov/alive/uav/", "uavcov/alive/uav/1/x", "uavcov", "", "uavcov/uav/*/tour",
    "uavcov/uav/01/tour", "uavcov/alive/uav/007", "uavcov/uav/\u0661/tour",  # not canonical ids
])
def test_other_keys_parse_to_none(key: str) -> None:
    assert KeySpace().parse_uav(key) is None


def test_namespaces_do_not_mix() -> None:
    assert KeySpace("a/b").parse_uav(KeySpace("a").tour(1)) is None
    assert KeySpace("a").parse_uav(KeySpace("a/b").tour(1)) is None
    assert KeySpace("a/b").parse_uav("a/b/uav/5/tour") == (5, "tour")


@pytest.mark.parametrize("namespace", ["", "a//b", "a/", "/a", "a/*", "**", "a b", "$x",
                                       "a/b?c", "a#b", "ns/\u00e9"])
def test_a_bad_namespace_is_refused_naming_it(namespace: str) -> None:
    with pytest.raises(ValueError, match="namespace") as err:
        KeySpace(namespace)
    assert repr(namespace) in str(err.value)


@pytest.mark.parametrize("uav_id", [0, -3])
def test_uav_ids_start_at_one(uav_id: int) -> None:
    keys = KeySpace()
    with pytest.raises(ValueError, match=f"UAV id {uav_id}"):
        keys.telemetry(uav_id)
    with pytest.raises(ValueError, match=f"UAV id {uav_id}"):
        keys.alive_uav(uav_id)
