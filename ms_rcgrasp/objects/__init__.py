"""Objects of the scene."""

from .cup import CupSpec, build_cup, load_cup_spec

__all__ = ["CupSpec", "build_cup", "load_cup_spec"]
