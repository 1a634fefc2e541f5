"""Locomotion task names read without any simulator: 'antmaze-medium-navigate-v0' -> family, maze, dataset type.

``mango_loco.tasks`` (which knows the valid tasks) and the Table 6 presets both read names through here.
"""

from __future__ import annotations

LOCO_FAMILIES = ("antmaze", "antsoccer", "pointmaze")


def split_loco_name(name: str) -> tuple[str, str, str] | None:
    """``(family, maze, dataset type)`` of a name shaped like a locomotion task's, else None."""
    parts = name.split("-")
    if len(parts) == 4 and parts[0] in LOCO_FAMILIES and parts[3] == "v0":
        return parts[0], parts[1], parts[2]
    return None
