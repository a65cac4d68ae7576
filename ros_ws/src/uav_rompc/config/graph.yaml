# Parameters of the uav-rompc node graph: lockstep mode, scenario A.
#
#   plant|estimator|mpc|controller --ros-args --params-file graph.yaml \
#       [--params-file realtime.yaml] -p bundle_path:=out/controller_bundle.npz
#
# The `/**` section is read by every node of the graph, so all of them agree on the
# bundle, the scenario and the mode; a later --params-file or -p overrides it. The
# plant's own parameters (duration, seed, disturbances, noise) are in
# fom_sim/config/plant.yaml.
/**:
  ros__parameters:
    # Controller bundle of the offline pipeline (./run.sh writes out/controller_bundle.npz).
    # Required: a node started without it exits with an error naming this parameter.
    bundle_path: ""
    # SHA-256 config hash the bundle must have been built from ("" accepts any bundle);
    # report.json has it under meta.bundle_config_hash.
    expected_config_hash: ""
    # A (paper V.C.1), B (V.C.2, 50 s pre-intercept flight first) or state (start at
    # initial_state: dp_x, dp_z, dtheta, dp_x_dot, dp_z_dot, dtheta_dot in m, rad, m/s,
    # rad/s, fluid at rest; estimator and nominal ROM start from the first measurement).
    scenario: "A"
    initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # lockstep: sim time from the plant's /clock, the plant steps only when the command
    # of the current step has arrived. realtime: wall-clock timers (realtime.yaml).
    mode: "lockstep"
    # The nodes keep time by the stamps of the messages (run time k h, the same in both
    # modes), so they need no sim time; true makes every node also follow /clock
    # (rclpy time source: one more callback per node and substep, ~20 % slower).
    use_sim_time: false
    # Period of each node's /diagnostics status (wall-clock seconds).
    diagnostics_period: 1.0
    # true when a recorder records the run (scripts/run_graph.sh): every writer waits
    # until the recorder has matched it before the plant starts, and no node sends a
    # status before its /diagnostics writer has, so the recording is complete.
    wait_for_recorder: false

    # --- the MPC node's (the other nodes do not declare them) ---
    # Realtime: a QP solved in more seconds than this is not used; the MPC flies the
    # shifted previous plan completed by the terminal law instead (a fallback plan).
    # Lockstep ignores it (the plant waits for the plan; timing would make runs differ).
    qp_time_budget: 0.02
    # Wave-off (docs/graph.md, "Faults"): when the QP fails after this many fallback plans
    # in a row (or the first QP fails, or a shifted plan is infeasible), the MPC abandons
    # the approach for good and flies the climb-out law at waveoff_climb_rate (m/s up,
    # relative to the glideslope; its steady input must lie in the tightened input box).
    waveoff_after_fallbacks: 10
    waveoff_climb_rate: 2.0
    # Fault injection: MPC steps (0 at t = 0) whose QP is reported failed, and whose QP
    # takes inject_qp_delay s longer (over the realtime budget), e.g. [40, 41, 42].
    inject_qp_failures: []
    inject_qp_overruns: []
    inject_qp_delay: 0.03
