"""The semantic classes every geom carries: CARLA 0.9.10+'s ids, so labels compare with EventScape's.

A geom's class is the first entry of its user data (``geom_user[:, 0]`` of the compiled model);
the renderer labels a pixel that sees no geom with :data:`SKY_CLASS`.
"""

from enum import IntEnum

__all__ = ["SemanticClass", "CLASSES", "SKY_CLASS"]


class SemanticClass(IntEnum):
    """CARLA's semantic class ids; the lower-case member names are CARLA's class names."""

    UNLABELED = 0
    BUILDING = 1
    FENCE = 2
    OTHER = 3
    PEDESTRIAN = 4
    POLE = 5
    ROADLINE = 6
    ROAD = 7
    SIDEWALK = 8
    VEGETATION = 9
    VEHICLE = 10
    WALL = 11
    TRAFFICSIGN = 12
    SKY = 13
    GROUND = 14
    BRIDGE = 15
    RAILTRACK = 16
    GUARDRAIL = 17
    TRAFFICLIGHT = 18
    STATIC = 19
    DYNAMIC = 20
    WATER = 21
    TERRAIN = 22


CLASSES: dict[int, str] = {int(c): c.name.lower() for c in SemanticClass}
SKY_CLASS: int = int(SemanticClass.SKY)
