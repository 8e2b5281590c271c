"""Pierside: mixed-initiative planning and control for AUV fleets."""

__version__ = "0.1.0"
