# Realtime mode: give it after graph.yaml (--params-file graph.yaml --params-file
# realtime.yaml). A wall-clock timer drives the plant (100 Hz, holds the last command);
# the other nodes follow its messages (the MPC solves one plan per 5 substeps, 20 Hz);
# no /clock, so no node uses sim time. The plant counts deadline
# misses and the measurement-to-command latency and publishes them on /diagnostics.
/**:
  ros__parameters:
    mode: "realtime"
