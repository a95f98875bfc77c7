"""Walls: the course layout, the mason's planner and the wall-quality figures."""
