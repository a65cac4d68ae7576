"""Run-time core classes (no rclpy): plant integrator, estimator, MPC, control law.

The ROS nodes and the offline reference simulator both compose these classes.
"""
