"""Franka Panda in MuJoCo driven by Pinocchio inverse kinematics, workspace mapping, trajectories,
rendering and the simulator node.

Importing this package first makes MuJoCo's offscreen OpenGL safe beside torch's CUDA build
(:func:`mujoco_sim_node.offscreen_gl.prepare`): see that module for why.
"""
from .offscreen_gl import prepare as _prepare_offscreen_gl

_prepare_offscreen_gl()
