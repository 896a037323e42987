"""Simulation: the MuJoCo world (MjSpec composition), cameras, robot, grasp mechanics."""
