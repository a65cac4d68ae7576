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
    RELIABLE, KEEP_LAST(4000): the plant advances only when the command for
    the current step has arrived, so nothing may be dropped. The loop itself never
    has more than a step or two in flight, but a reliable KEEP_LAST writer drops its
    oldest sample once ``depth`` samples wait for a slow reader's acknowledgement, so
    the depth is the slack the recorder has (and any other listener that does not
    pace the loop): 4000 samples, 8 s of a lockstep run at 5 x real time. That also
    covers the repair of a lost sample, which Fast DDS resends only after the reader's
    next acknowledgement (its default heartbeat period is 3 s); the reader meanwhile holds the
    later samples back to deliver in order. KEEP_LAST (not KEEP_ALL) means a stalled
    reader can never block a writer. Durability: ``writer_qos`` below.
REALTIME
    The same streams in realtime mode. Like ``qos_profile_sensor_data``: BEST_EFFORT,
    VOLATILE, but KEEP_LAST(1), because a controller running on wall-clock timers
    wants the newest sample and never a backlog; a late or lost sample is what the
    latency and deadline-miss figures measure. The graph's own readers of the loop's
    streams keep KEEP_LAST(:data:`SUPERVISED_DEPTH`) ("Supervision" below).
STATIC
    Data published once and needed by nodes that start later (bundle metadata,
    constraint sets): RELIABLE, KEEP_LAST(1), TRANSIENT_LOCAL (latched).
CLOCK
    ``/clock`` from the plant in lockstep mode: KEEP_LAST(4000), RELIABLE.
    rclpy's time source subscribes BEST_EFFORT with depth 1, which matches; a reliable
    writer also serves reliable readers, and its depth gives the recorder the same
    slack as on LOCKSTEP.
DIAGNOSTICS
    ``/diagnostics``: RELIABLE, KEEP_LAST(10), VOLATILE (the ROS default profile).

Supervision (realtime): the loop's 100 Hz streams (:data:`SUPERVISED`: measurement,
applied command, command, estimate, nominal state) carry a DEADLINE of
:data:`DEADLINE_PERIODS` substeps and an AUTOMATIC liveliness lease of
:data:`LIVELINESS_LEASE_S`, offered by their writer and requested by the graph's
readers (``topic_qos(topic, "realtime", h)``): a reader that gets no sample for that
long has a "requested deadline missed" event, one whose writer's process stops
asserting its liveliness (frozen, killed) a "liveliness changed" event, which the nodes
turn into diagnostics (``msgs_util.graph_node``, "Supervision"). A writer's offered
deadline and lease must not exceed the reader's requested ones, or the two do not
match; the recorder and other listeners request none and match every writer. Their
queues are KEEP_LAST(:data:`SUPERVISED_DEPTH`), not 1: the readers take every sample as
it comes (event-driven callbacks, not timers), so a deeper queue adds no backlog in a
working graph, and a burst of other samples (a flood) no longer pushes the real one out
before it is taken.

``stream_qos(mode)`` picks the profile of the per-step streams for a run mode;
``topic_qos(topic, mode)`` is the graph's readers' profile of each topic of
:mod:`msgs_util.topics`: ``/clock`` CLOCK, ``/diagnostics`` DIAGNOSTICS, the MPC's
two 20 Hz topics (``plan``, ``nominal_input``) LOCKSTEP in both modes (they are
solved ahead of time and must not be lost or overwritten: the MPC publishes two
plans back to back at the hand-over), every other topic ``stream_qos(mode)``.

Writers and the recorder: ``writer_qos(topic, mode)`` is ``topic_qos`` with
TRANSIENT_LOCAL durability wherever it is RELIABLE, and ``recorder_qos(mode, topic)``
asks for TRANSIENT_LOCAL on those topics in lockstep. The start gate
(``msgs_util.graph_node``) counts the subscriptions a *writer* has matched, but a
VOLATILE reader that matches the writer a moment later, on its side, drops what was
sent in between. (``/clock`` had one more hole while the recorder used ``use_sim_time``:
that time source's reader could reach the count before its recording reader existed.)
Samples lost at the end of a run, when a writer exits before a lost sample is sent
again, are another matter: ``GraphNode.wait_for_acks``. A TRANSIENT_LOCAL reader gets
the writer's history (``depth`` samples) whenever it matches, so the recording of a
lockstep run is complete. The graph's own readers stay VOLATILE: a node that joins
late, or restarts, must not be handed a backlog of old samples. A VOLATILE reader
matches a TRANSIENT_LOCAL writer; the time source's BEST_EFFORT ``/clock`` reader too.
"""

from rclpy.duration import Duration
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


#: Queue depth of the recorder's subscriptions and history of the lockstep writers:
#: 8 s of a lockstep run at 5 x real time (500 samples a second per topic), so a slow
#: disk write or a lost sample's repair (LOCKSTEP above) drops nothing.
RECORDER_DEPTH = 4000

LOCKSTEP = _profile(RECORDER_DEPTH, ReliabilityPolicy.RELIABLE)
REALTIME = _profile(1, ReliabilityPolicy.BEST_EFFORT)
STATIC = _profile(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = _profile(RECORDER_DEPTH, ReliabilityPolicy.RELIABLE)
DIAGNOSTICS = _profile(10, ReliabilityPolicy.RELIABLE)


#: Substeps without a sample before a supervised realtime reader reports it (3 x 10 ms).
DEADLINE_PERIODS = 3
#: Seconds a supervised writer's process may be silent to DDS (frozen, killed) before its
#: readers see it not alive (AUTOMATIC liveliness: asserted by the participant itself).
LIVELINESS_LEASE_S = 0.5
#: Queue depth of the supervised realtime readers: the real sample survives a burst of
#: this many minus one other samples between two takes (a flood, docs/security.md).
SUPERVISED_DEPTH = 8
#: The realtime streams with a deadline (module docstring, "Supervision").
SUPERVISED = (
    topics.MEASUREMENT,
    topics.APPLIED_COMMAND,
    topics.COMMAND,
    topics.ESTIMATE,
    topics.NOMINAL_STATE,
)


def supervised(topic: str, mode: str) -> bool:
    """Whether ``topic`` has a deadline in ``mode`` (realtime loop streams)."""
    return mode == "realtime" and topic in SUPERVISED


def _supervised(seconds: float) -> QoSProfile:
    """REALTIME with the deadline, the liveliness lease and a queue that keeps the real
    sample through a burst (module docstring, "Supervision")."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUPERVISED_DEPTH,
        reliability=REALTIME.reliability,
        durability=REALTIME.durability,
        liveliness=LivelinessPolicy.AUTOMATIC,
        liveliness_lease_duration=Duration(nanoseconds=round(LIVELINESS_LEASE_S * 1e9)),
        deadline=Duration(nanoseconds=round(seconds * 1e9)),
    )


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


def recorder_qos(mode: str, topic: str | None = None) -> QoSProfile:
    """Return the recorder's subscription profile for a run mode (and topic).

    Same reliability as ``stream_qos(mode)`` (so it matches the writers and, in
    lockstep, records every message), with a ``RECORDER_DEPTH`` deep queue. In
    lockstep, a graph ``topic`` is read TRANSIENT_LOCAL, so samples sent before the
    reader matched are delivered from the writer's history (module docstring); any
    other topic (or ``topic`` None) VOLATILE, which matches every writer.

    Parameters
    ----------
    mode : {"lockstep", "realtime"}
        Run mode of the graph.
    topic : str, optional
        The topic to record.
    """
    _check_mode(mode)
    durable = mode == "lockstep" and topic is not None and _graph_topic(topic) is not None
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORDER_DEPTH,
        reliability=stream_qos(mode).reliability,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


def _graph_topic(topic: str) -> str | None:
    """The name of :data:`msgs_util.topics.ALL_TOPICS` that ``topic`` is (a leading
    ``/`` or not), or None."""
    for name in topics.ALL_TOPICS:
        if topic.lstrip("/") == name.lstrip("/"):
            return name
    return None


def topic_qos(topic: str, mode: str, h: float | None = None) -> QoSProfile:
    """Return the profile of one graph topic in a run mode (module docstring).

    Parameters
    ----------
    topic : str
        A name of :data:`msgs_util.topics.ALL_TOPICS`.
    mode : {"lockstep", "realtime"}
        Run mode of the graph.
    h : float, optional
        The loop's substep (s): with it, a supervised realtime stream gets its deadline
        of :data:`DEADLINE_PERIODS` substeps (the graph's readers and writers).
    """
    _check_mode(mode)
    if h is not None and supervised(topic, mode):
        return _supervised(DEADLINE_PERIODS * h)
    if topic == topics.CLOCK:
        return CLOCK
    if topic == topics.DIAGNOSTICS:
        return DIAGNOSTICS
    if topic in (topics.PLAN, topics.NOMINAL_INPUT):
        return LOCKSTEP
    if topic not in topics.ALL_TOPICS:
        raise ValueError(f"unknown topic {topic!r}; expected one of {topics.ALL_TOPICS}")
    return stream_qos(mode)


def writer_qos(topic: str, mode: str, h: float | None = None) -> QoSProfile:
    """Return the profile of the graph's writer of ``topic`` in a run mode.

    ``topic_qos(topic, mode, h)`` with TRANSIENT_LOCAL durability where that is RELIABLE
    (the lockstep streams, ``/clock``, ``/diagnostics``, the plans): a reader that
    matches late, the recorder, still gets every sample (module docstring).
    """
    profile = topic_qos(topic, mode, h)
    if profile.reliability != ReliabilityPolicy.RELIABLE:
        return profile
    return _profile(profile.depth, profile.reliability, DurabilityPolicy.TRANSIENT_LOCAL)
