"""QoS profiles in rosbag2's metadata format, version 9 (ROS 2 Jazzy).

rosbag2 (``rosbag2_storage/src/rosbag2_storage/qos.cpp``) stores each offered profile as a mapping
``history, depth, reliability, durability, deadline, lifespan, liveliness,
liveliness_lease_duration, avoid_ros_namespace_conventions``; from version 9 the policies are the
rmw short names (``keep_last``, ``reliable``, ``transient_local``, ``automatic``, ``unknown``, ...)
and durations are ``{sec, nsec}``. In ``metadata.yaml`` the profiles are a YAML list; in the MCAP
channel metadata ``offered_qos_profiles`` they are that list dumped to a YAML string.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .rosbag2_yaml import dump

__all__ = ['INFINITE_NS', 'DEFAULT_OFFERED_QOS', 'qos_profile_dict', 'qos_profiles', 'serialize_qos_profiles']

INFINITE_NS = 2**63 - 1
"""RMW_DURATION_INFINITE [ns]: stored as sec 9223372036, nsec 854775807."""

_INFINITE = {'sec': INFINITE_NS // 10**9, 'nsec': INFINITE_NS % 10**9}

DEFAULT_OFFERED_QOS: dict[str, Any] = {
    'history': 'unknown',
    'depth': 0,
    'reliability': 'reliable',
    'durability': 'volatile',
    'deadline': dict(_INFINITE),
    'lifespan': dict(_INFINITE),
    'liveliness': 'automatic',
    'liveliness_lease_duration': dict(_INFINITE),
    'avoid_ros_namespace_conventions': False,
}
"""What ``ros2 bag record`` stores for a default publisher as Fast DDS reports it (endpoint info
carries no history, so ``unknown`` / depth 0; deadline, lifespan and lease are infinite)."""

_KEYS = tuple(DEFAULT_OFFERED_QOS)
_POLICIES = {
    'history': {'system_default', 'keep_last', 'keep_all', 'unknown'},
    'reliability': {'system_default', 'reliable', 'best_effort', 'unknown', 'best_available'},
    'durability': {'system_default', 'transient_local', 'volatile', 'unknown', 'best_available'},
    'liveliness': {'system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available'},
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _policy(key: str, value: Any) -> str:
    """A policy as its rmw short name (accepts rclpy enums, their names and short names)."""
    name = getattr(value, 'name', value)
    text = str(name).lower()
    if text not in _POLICIES[key]:
        raise ValueError(f'QoS {key} {value!r} is not one of {sorted(_POLICIES[key])}')
    return text


def _duration(key: str, value: Any) -> dict[str, int]:
    """A duration as ``{sec, nsec}`` (accepts such a dict, an rclpy Duration or nanoseconds)."""
    if isinstance(value, Mapping):
        return {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
    ns = getattr(value, 'nanoseconds', value)
    if isinstance(ns, bool) or not isinstance(ns, int) or ns < 0:
        raise ValueError(f'QoS {key} {value!r} is not a duration (dict sec/nsec, rclpy Duration or ns >= 0)')
    ns = min(ns, INFINITE_NS)
    return {'sec': ns // 10**9, 'nsec': ns % 10**9}


def qos_profile_dict(profile: Any = None) -> dict[str, Any]:
    """One QoS profile as rosbag2 stores it (version 9).

    Parameters
    ----------
    profile : mapping, rclpy.qos.QoSProfile or None
        A mapping with some of the nine keys (the rest from :data:`DEFAULT_OFFERED_QOS`), or any
        object with the nine attributes (an rclpy ``QoSProfile``; an rclpy ``TopicEndpointInfo``
        is unwrapped through its ``qos_profile``). ``None`` gives the default profile.

    Returns
    -------
    dict
        The nine keys in rosbag2's order.

    Raises
    ------
    ValueError
        On an unknown key, policy name or a malformed duration.
    """
    if profile is None:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in DEFAULT_OFFERED_QOS.items()}
    profile = getattr(profile, 'qos_profile', profile)
    if isinstance(profile, Mapping):
        unknown = set(profile) - set(_KEYS)
        if unknown:
            raise ValueError(f'unknown QoS keys {sorted(unknown)}; expected some of {list(_KEYS)}')
        values = {**DEFAULT_OFFERED_QOS, **profile}
    else:
        values = {k: getattr(profile, k, DEFAULT_OFFERED_QOS[k]) for k in _KEYS}
    out: dict[str, Any] = {}
    for key in _KEYS:
        value = values[key]
        if key in _POLICIES:
            out[key] = _policy(key, value)
        elif key in _DURATIONS:
            out[key] = _duration(key, value)
        elif key == 'depth':
            out[key] = int(value)
        else:
            out[key] = bool(value)
    return out


def qos_profiles(profiles: Iterable[Any] | None) -> list[dict[str, Any]]:
    """A topic's offered profiles as rosbag2 dicts.

    Parameters
    ----------
    profiles : iterable or None
        Profiles accepted by :func:`qos_profile_dict`; ``None`` means one default profile.

    Returns
    -------
    list of dict
        One dict per profile.
    """
    if profiles is None:
        return [qos_profile_dict()]
    if isinstance(profiles, Mapping) or hasattr(profiles, 'history'):
        profiles = [profiles]
    return [qos_profile_dict(p) for p in profiles]


def serialize_qos_profiles(profiles: list[dict[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string (``YAML::Dump`` of the list).

    Parameters
    ----------
    profiles : list of dict
        Profiles as returned by :func:`qos_profiles`.

    Returns
    -------
    str
        A YAML block sequence, ``[]`` for no profile.
    """
    return dump(profiles)
