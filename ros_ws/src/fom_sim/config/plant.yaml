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
    # Step 0 is published once this many subscribers listen to the measurement (e.g. 2
    # with the recorder), so no node misses the start; 0 starts at once.
    min_subscribers: 1
    # Exit (code 0) once the run is complete instead of idling.
    shutdown_when_done: false
    # Lockstep: re-publish the current step's outputs when no command came for this
    # many wall-clock seconds (a node that joined late catches up).
    step_timeout: 1.0
