"""Pictures for humans: top-down maps of scenes and episodes (host-only)."""

from longhot_mjx.viz.topdown import draw_topdown, map_shape, world_to_pixel

__all__ = ["draw_topdown", "map_shape", "world_to_pixel"]
