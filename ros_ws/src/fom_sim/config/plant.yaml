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
    # split like offline.control.simulator.simulate, so a run repeats that simulation.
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
