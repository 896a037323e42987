"""The pipeline stages: the one enumeration that errors, timings and results are keyed by.

A module of its own (it imports nothing from hiwe) so that :mod:`hiwe.errors` and :mod:`hiwe.types` can both use
it without importing each other in a cycle; :mod:`hiwe.types` re-exports it.
"""

from __future__ import annotations

from enum import Enum


class Stage(str, Enum):
    """The pipeline stages, in order. Failures and timings are keyed by these."""

    OBSERVE = "observe"
    POINT = "point"
    LIFT = "lift"
    PLAN = "plan"
    GRASP = "grasp"
    MOTION = "motion"
    EVALUATE = "evaluate"
