"""Perception (Section 3.3): a stone's 6-DoF pose from wrist RGB-D views.

Open3D is imported inside the functions that need it, so the rest of drystack works without it.
"""
