"""Names and sizes of the longitudinal rigid-body model (paper eq. 4), shared by every layer.

State ``[dxi, dxi_dot] = [dp_x, dp_z, dtheta, dp_x_dot, dp_z_dot, dtheta_dot]`` in the
relative frame R that moves along the glideslope; input ``u = [dT_c, dM_c]``;
disturbance ``d = [d_x, d_z, d_theta]``. Signs and frames: docs/conventions.md.
"""

RIGID_STATES = ("dp_x", "dp_z", "dtheta", "dp_x_dot", "dp_z_dot", "dtheta_dot")
INPUTS = ("dT_c", "dM_c")
DISTURBANCES = ("d_x", "d_z", "d_theta")
N_RIGID = 6
