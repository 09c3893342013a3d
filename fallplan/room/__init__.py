"""The room: its specification, 2-D geometry and (in :mod:`fallplan.room.scene`) its Drake scene.

Importing this package does not import Drake; ``fallplan.room.scene`` does.
"""

from fallplan.room.geometry import Rectangles, RoomGeometry
from fallplan.room.spec import Room, load_room, room_from_dict

__all__ = ["Rectangles", "Room", "RoomGeometry", "load_room", "room_from_dict"]
