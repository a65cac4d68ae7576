"""The nonlinear CFD in the loop (issue 19): the nonlinear aircraft's file and the experiment."""
