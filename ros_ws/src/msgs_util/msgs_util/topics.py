"""Topic names of the uav-rompc node graph (DESIGN.md section 6), defined once.

Every node, the recorder and the offline MCAP readers take their names from here, so a
rename is one edit. This module imports nothing from ROS.

Per-vehicle topics are *relative* names: they resolve inside the node's namespace, so
``--ros-args -r __ns:=/uav1`` moves a whole graph without remapping each topic.
``/clock`` and ``/diagnostics`` are absolute because ROS tools expect them there:
rclpy's time source subscribes to ``/clock`` when ``use_sim_time`` is true, and
diagnostic aggregators read ``/diagnostics``.

=================  ==============================  ======  ==================================
name               from -> to                       rate    content
=================  ==============================  ======  ==================================
MEASUREMENT        plant -> estimator, recorder     100 Hz  noisy output y^f = C^f x^f + v:
                                                            [dp_x, dp_z, dtheta, dp_x_dot,
                                                            dp_z_dot, dtheta_dot]
GROUND_TRUTH       plant -> recorder                100 Hz  true rigid-body state of the FOM
COMMAND            controller -> plant              100 Hz  u = [dT_c, dM_c] from eq. 16
APPLIED_COMMAND    plant -> estimator, recorder     100 Hz  the input the plant actually
                                                            integrated over the step (in
                                                            realtime mode the held last
                                                            command)
ESTIMATE           estimator -> controller          100 Hz  ROM state estimate x_hat (eq. 15)
PLAN               mpc -> controller, recorder      20 Hz   nominal state x_bar_k and the
                                                            horizon's predicted inputs and
                                                            states from the QP (eq. 14)
NOMINAL_INPUT      mpc -> controller, recorder      20 Hz   u_bar*_{k|k}, first input of the
                                                            optimal sequence, with the nominal
                                                            state x_bar_k it was planned from
NOMINAL_STATE      controller -> mpc, recorder      100 Hz  nominal ROM state x_bar at every
                                                            substep (eq. 12); the MPC takes its
                                                            initial x_bar from it at t = 0
DIAGNOSTICS        every node -> recorder           ~1 Hz   status, QP solve time, deadline
                                                            misses (diagnostic_msgs)
CLOCK              plant -> recorder (lockstep)     100 Hz  simulation time (rosgraph_msgs)
CARRIER            carrier -> recorder (scenario L) 100 Hz  the ship: heave, pitch, roll and
                                                            their rates, speed (nav_msgs)
TOUCHDOWN_POINT    carrier -> mpc, recorder (L)     100 Hz  the target touchdown point on
                                                            the moving deck (nav_msgs); the
                                                            MPC's deck-motion compensation
=================  ==============================  ======  ==================================

The two carrier topics exist in a landing run (scenario L) only, where the carrier node
(``fom_sim.carrier_node``) publishes them at every substep the plant reaches (it takes
the time from the stamps of ``ground_truth``): :data:`LANDING_NODES` and
:data:`LANDING_READERS` are what such a run adds to the graph.

``TOPIC_TYPES`` maps every name to its ROS 2 message type ("package/msg/Type"), for the
recorder's schemas and for readers of the MCAP files; ``msgs_util.convert`` documents
how each vector is laid out in its message. ``READERS`` says which nodes of the graph
subscribe to each topic (the recorder aside): before a run starts, every writer waits
until it has matched that many readers (``msgs_util.graph_node``); ``WRITERS`` which
nodes publish on each control topic (any other publisher there is an intruder).
"""

MEASUREMENT = "measurement"
GROUND_TRUTH = "ground_truth"
COMMAND = "command"
APPLIED_COMMAND = "applied_command"
ESTIMATE = "estimate"
PLAN = "plan"
NOMINAL_INPUT = "nominal_input"
NOMINAL_STATE = "nominal_state"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
CARRIER = "carrier"
TOUCHDOWN_POINT = "touchdown_point"

#: Every topic of the graph, in the order of the table above (the recorder's default).
ALL_TOPICS = (
    MEASUREMENT,
    GROUND_TRUTH,
    COMMAND,
    APPLIED_COMMAND,
    ESTIMATE,
    PLAN,
    NOMINAL_INPUT,
    NOMINAL_STATE,
    DIAGNOSTICS,
    CLOCK,
    CARRIER,
    TOUCHDOWN_POINT,
)

#: ROS 2 message type of every topic ("package/msg/Type", as in rosbag2 metadata).
TOPIC_TYPES: dict[str, str] = {
    MEASUREMENT: "nav_msgs/msg/Odometry",
    GROUND_TRUTH: "nav_msgs/msg/Odometry",
    COMMAND: "geometry_msgs/msg/WrenchStamped",
    APPLIED_COMMAND: "geometry_msgs/msg/WrenchStamped",
    ESTIMATE: "std_msgs/msg/Float64MultiArray",
    PLAN: "std_msgs/msg/Float64MultiArray",
    NOMINAL_INPUT: "std_msgs/msg/Float64MultiArray",
    NOMINAL_STATE: "std_msgs/msg/Float64MultiArray",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    CLOCK: "rosgraph_msgs/msg/Clock",
    CARRIER: "nav_msgs/msg/Odometry",
    TOUCHDOWN_POINT: "nav_msgs/msg/Odometry",
}

#: The four nodes of the graph (node names; the recorder is not one of them).
GRAPH_NODES = ("plant", "estimator", "mpc", "controller")
#: What a landing run (scenario L) adds: the carrier node, the plant's start gate waits
#: for it too.
LANDING_NODES = ("carrier",)

#: Node names that subscribe to each topic, the recorder aside (``/diagnostics``: the
#: plant, for its start gate, and the MPC, for the intrusion alarm; ``/clock``, lockstep
#: only: no node of the graph, which keeps time by the stamps of its authenticated inputs).
READERS: dict[str, tuple[str, ...]] = {
    MEASUREMENT: ("estimator",),
    GROUND_TRUTH: (),
    COMMAND: ("plant",),
    APPLIED_COMMAND: ("estimator",),
    ESTIMATE: ("controller",),
    PLAN: (),
    NOMINAL_INPUT: ("controller",),
    NOMINAL_STATE: ("mpc",),
    DIAGNOSTICS: ("plant", "mpc"),
    CLOCK: (),
    CARRIER: (),
    TOUCHDOWN_POINT: (),
}

#: The readers a landing run adds (the carrier keeps the plant's time by its ground truth;
#: the MPC takes the deck for its compensation from the touchdown point).
LANDING_READERS: dict[str, tuple[str, ...]] = {
    GROUND_TRUTH: ("carrier",),
    TOUCHDOWN_POINT: ("mpc",),
}

#: Node names that publish on each control topic (docs/security.md): a publisher of one
#: of these topics from any other node is an intruder (``msgs_util.graph_node``,
#: "Intrusion").
WRITERS: dict[str, tuple[str, ...]] = {
    MEASUREMENT: ("plant",),
    GROUND_TRUTH: ("plant",),
    COMMAND: ("controller",),
    APPLIED_COMMAND: ("plant",),
    ESTIMATE: ("estimator",),
    PLAN: ("mpc",),
    NOMINAL_INPUT: ("mpc",),
    NOMINAL_STATE: ("controller",),
    CLOCK: ("plant",),
    CARRIER: ("carrier",),
    TOUCHDOWN_POINT: ("carrier",),
}
