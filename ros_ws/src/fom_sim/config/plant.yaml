# Parameters of the plant node (fom_sim), on top of uav_rompc/config/graph.yaml. Under
# `/**` like there (the other nodes do not declare them, so they ignore them), so
# that a `-p name:=value` on the command line overrides them: rcl lets a section for
# a named node win over `-p`, which applies to `/**`.
/**:
  ros__parameters:
    # Seconds to fly after t = 0 (scenario B flies 50 s before t = 0 first); a whole
    # number of MPC steps (0.05 s).
    duration: 60.0
    # Seed of numpy.random.default_rng for the disturbance d and the sensor noise v,
    # split like rompc_core.simulator.simulate, so a run repeats that simulation.
    seed: 0
    # off | uniform (in the bundle's boxes d_box, v_box) | vertices (+-bound, p = 1/2)
    disturbance: "off"
    noise: "off"
    # Step 0 is published once the estimator, the mpc and the controller report on
    # /diagnostics that their writers have matched their readers (and the plant's own
    # have), so no message of the run is lost to discovery; false starts at once
    # (the plant alone). With wait_for_recorder (graph.yaml) the recorder is one of the
    # readers every writer waits for.
    wait_for_graph: true
    # Exit (code 0) once the run is complete instead of idling.
    shutdown_when_done: false
    # Lockstep: re-publish the current step's outputs when no command came for this
    # many wall-clock seconds (a safety net: with the start gate nothing is lost; a
    # re-published step shows up twice in a recording).
    step_timeout: 5.0
    # Realtime: a command is held at most this many seconds after the substep it was
    # for; then, while no newer command comes (the controller or the estimator has
    # stopped), the plant applies the safe command below.
    command_timeout: 0.2
    # Realtime: the safe command, [thrust N, moment N m] as a deviation from the bundle's
    # trim. [0.0, 0.0] is the trim itself: the steady approach the model is linearised
    # about, which holds the glideslope without feedback.
    safe_command: [0.0, 0.0]
    # Fault injection, realtime only (lockstep refuses them: the estimator would learn of
    # a loss only from the next measurement, so two in a row would stall the loop).
    # Probability that a measurement y_k is not published (one draw per substep from the
    # seed above, a stream of its own: d and v stay those of a run without losses).
    measurement_drop_probability: 0.0
    # A blackout: no measurement at all for blackout_duration s from the scenario time
    # blackout_start (s; t = 0 where the MPC takes over, scenario B starts at -50 s).
    blackout_start: 0.0
    blackout_duration: 0.0
