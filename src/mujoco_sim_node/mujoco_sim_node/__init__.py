"""Franka Panda in MuJoCo driven by Pinocchio inverse kinematics, workspace mapping, trajectories, rendering and the simulator node."""
