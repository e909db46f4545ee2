"""Trajectory planners behind one contract (``planners.base.Planner``) and a registry."""

from planners.base import Planner
from planners.registry import make_planner, planner_names

__all__ = ["Planner", "make_planner", "planner_names"]
