"""go1-stl: STL-PbRL training, export and evaluation for the Unitree Go1.

Importing this package is cheap (no torch, mujoco or warp); subpackages pull in what they need.
"""

__version__ = "0.1.0"
