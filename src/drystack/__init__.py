"""drystack: planning robotic dry stacking with irregular stones.

The method is Liu, Choi and Napp, "Planning for Robotic Dry Stacking with Irregular Stones"
(FSR 2019): a physics engine turns the continuous action space into a finite set of feasible
(physically stable) poses, and a hierarchical filter of masonry heuristics picks one.
"""

__version__ = "0.1.0"

from drystack.errors import DrystackError, DrystackWarning  # noqa: E402

__all__ = ["DrystackError", "DrystackWarning", "__version__"]
