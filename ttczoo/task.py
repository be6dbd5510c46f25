"""The task's constants (Manglik et al., IROS 2019): every default that defines the targets.

A frame is positive when a person in view is closer than ``NEAR_COLLISION_M``; labels come at
``FPS``; a window's target is the time to the first positive within ``HORIZON_S``. Each is a
parameter wherever it is used (``horizon_s=``, ``fps=``); these are the defaults, defined once.
"""

__all__ = ["FPS", "HORIZON_S", "NEAR_COLLISION_M"]

#: Look-ahead horizon of a window's target, seconds (TTC in 0.1 ... 6.0 s at 10 fps).
HORIZON_S = 6.0
#: Frame and label rate of the recordings, frames per second.
FPS = 10.0
#: A person closer than this (horizontal distance, metres) makes a frame positive.
NEAR_COLLISION_M = 1.0
