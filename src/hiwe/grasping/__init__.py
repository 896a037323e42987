"""Grasping: HGM (crop -> candidates -> collision filter -> selection) and the registry of candidate generators."""

from hiwe.registry import Registry

GRASP_GENERATORS = Registry("grasp generator")
GRASP_GENERATORS.add("antipodal", "hiwe.grasping.antipodal:AntipodalGenerator")
GRASP_GENERATORS.add("topdown", "hiwe.grasping.topdown:TopDownGenerator")

__all__ = ["GRASP_GENERATORS"]
