"""QoS profiles of the uav-rompc node graph, defined once.

A publisher and its subscribers take the same profile from here. Compatibility rule
of DDS to keep in mind: a BEST_EFFORT reader matches any writer, a RELIABLE reader
matches only RELIABLE writers; a TRANSIENT_LOCAL reader matches only TRANSIENT_LOCAL
writers. A mismatch shows up as silence, not as an error, so do not build profiles
ad hoc in a node. Every policy that matters is set explicitly (liveliness AUTOMATIC
included), so no profile depends on the middleware's "system default".

Profiles
--------
LOCKSTEP
    Measurements, commands and every other per-step stream in lockstep mode.
    RELIABLE, KEEP_LAST(1000), VOLATILE: the plant advances only when the command for
    the current step has arrived, so nothing may be dropped. The loop itself never
    has more than a step or two in flight, but a reliable KEEP_LAST writer drops its
    oldest sample once ``depth`` samples wait for a slow reader's acknowledgement, so
    the depth is the slack the recorder has (and any other listener that does not
    pace the loop): 1000 samples, 4 s of a lockstep run at 2.5 x real time. KEEP_LAST
    (not KEEP_ALL) means a stalled reader can never block a writer.
REALTIME
    The same streams in realtime mode. Like ``qos_profile_sensor_data``: BEST_EFFORT,
    VOLATILE, but KEEP_LAST(1), because a controller running on wall-clock timers
    wants the newest sample and never a backlog; a late or lost sample is what the
    latency and deadline-miss figures measure.
STATIC
    Data published once and needed by nodes that start later (bundle metadata,
    constraint sets): RELIABLE, KEEP_LAST(1), TRANSIENT_LOCAL (latched).
CLOCK
    ``/clock`` from the plant in lockstep mode: KEEP_LAST(1000), RELIABLE, VOLATILE.
    rclpy's time source subscribes BEST_EFFORT with depth 1, which matches; a reliable
    writer also serves reliable readers, and its depth gives the recorder the same
    slack as on LOCKSTEP.
DIAGNOSTICS
    ``/diagnostics``: RELIABLE, KEEP_LAST(10), VOLATILE (the ROS default profile).

``stream_qos(mode)`` and ``recorder_qos(mode)`` pick the profile for a run mode;
``topic_qos(topic, mode)`` is the writers' (and the graph's readers') profile of each
topic of :mod:`msgs_util.topics`: ``/clock`` CLOCK, ``/diagnostics`` DIAGNOSTICS, the
MPC's two 20 Hz topics (``plan``, ``nominal_input``) LOCKSTEP in both modes (they are
solved ahead of time and must not be lost or overwritten: the MPC publishes two
plans back to back at the hand-over), every other topic ``stream_qos(mode)``. A
BEST_EFFORT recorder reader matches all of them.
"""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from msgs_util import topics

#: The two run modes of the graph (DESIGN.md section 6).
MODES = ("lockstep", "realtime")


def _profile(
    depth: int,
    reliability: ReliabilityPolicy,
    durability: DurabilityPolicy = DurabilityPolicy.VOLATILE,
) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


#: Queue depth of the recorder's subscriptions: about 10 s of a 100 Hz stream, so
#: a slow disk write does not drop messages; the lockstep writers keep as many.
RECORDER_DEPTH = 1000

LOCKSTEP = _profile(RECORDER_DEPTH, ReliabilityPolicy.RELIABLE)
REALTIME = _profile(1, ReliabilityPolicy.BEST_EFFORT)
STATIC = _profile(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = _profile(RECORDER_DEPTH, ReliabilityPolicy.RELIABLE)
DIAGNOSTICS = _profile(10, ReliabilityPolicy.RELIABLE)


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def stream_qos(mode: str) -> QoSProfile:
    """Return the profile of the per-step streams (measurement, command, estimate, ...).

    Parameters
    ----------
    mode : {"lockstep", "realtime"}
        Run mode of the graph.

    Returns
    -------
    QoSProfile
        ``LOCKSTEP`` or ``REALTIME``.
    """
    _check_mode(mode)
    return LOCKSTEP if mode == "lockstep" else REALTIME


def recorder_qos(mode: str) -> QoSProfile:
    """Return the recorder's subscription profile for a run mode.

    Same reliability as ``stream_qos(mode)`` (so it matches the writers and, in
    lockstep, records every message), with a ``RECORDER_DEPTH`` deep queue.

    Parameters
    ----------
    mode : {"lockstep", "realtime"}
        Run mode of the graph.
    """
    _check_mode(mode)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORDER_DEPTH,
        reliability=stream_qos(mode).reliability,
        durability=DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


def topic_qos(topic: str, mode: str) -> QoSProfile:
    """Return the profile of one graph topic in a run mode (module docstring).

    Parameters
    ----------
    topic : str
        A name of :data:`msgs_util.topics.ALL_TOPICS`.
    mode : {"lockstep", "realtime"}
        Run mode of the graph.
    """
    _check_mode(mode)
    if topic == topics.CLOCK:
        return CLOCK
    if topic == topics.DIAGNOSTICS:
        return DIAGNOSTICS
    if topic in (topics.PLAN, topics.NOMINAL_INPUT):
        return LOCKSTEP
    if topic not in topics.ALL_TOPICS:
        raise ValueError(f"unknown topic {topic!r}; expected one of {topics.ALL_TOPICS}")
    return stream_qos(mode)
