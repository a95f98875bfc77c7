"""Perception (Section 3.3): a stone's 6-DoF pose from wrist RGB-D views.

- :mod:`~drystack.perception.camera`: the simulated wrist camera (intrinsics, view poses, depth
  noise, camera-pose error, rendering, depth images to point clouds).
- :mod:`~drystack.perception.pipeline`: table removal, view merging, global registration + ICP,
  the flip guard, :class:`~drystack.perception.pipeline.DetectionResult`.
- :mod:`~drystack.perception.clouds`: PLY/PCD point clouds and camera-pose files.
- :mod:`~drystack.perception.bench`: the accuracy experiment.
- :mod:`~drystack.perception.commands`: ``drystack detect`` and ``drystack bench perception``.

Open3D is imported inside the functions that need it, so the rest of drystack works without it.
"""
