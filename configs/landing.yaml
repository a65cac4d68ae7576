# The controller for the carrier landing in turbulence (docs/landing.md, section 3.1):
# the paper's LQR weights (offline/synthesis/settings.py) with tighter vertical and
# pitch-rate tracking for K, and an estimator L that has the Dryden gust of light
# turbulence (W20 15 kt at 30 m) in its process noise. Everything else is the default.
#   ./run.sh --config configs/landing.yaml --out out/landing
#   python -m offline.cli montecarlo --scenarios L --bundle out/landing/controller_bundle.npz
control:
  q_dp_z: 1000.0        # paper 10
  q_dp_z_dot: 10000.0   # paper 100
  q_dtheta_dot: 100000.0  # paper 100
  estimator_gust_w20_knots: 15.0  # paper: no gust in L (0)
  estimator_gust_altitude_m: 30.0
