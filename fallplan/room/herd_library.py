"""The design study's object library, restated: what each QR code of a blueprint stands for.

A blueprint tag reads ``"<Name> <code>"``. For furniture and doors the code gives the support level
of the fall-risk model, for lights the intensity. The codes and values are the study's facts; the
names, kinds and heights are ours (the fall-risk model is planar; heights only shape the Drake
scene). Floor surfaces carry no tags: the main room's floor risk is 1.0, the bathroom's 1.05.
The study's ``Sink`` and ``Sink-Bath`` tags carry each other's codes (both support 1.1).
"""

from __future__ import annotations

from dataclasses import dataclass

#: Floor risk of the main room and of the bathroom (the region that holds the toilet).
MAIN_ROOM_FLOOR_RISK = 1.0
BATHROOM_FLOOR_RISK = 1.05


@dataclass(frozen=True)
class LibraryObject:
    """One code of the library: what it is and its support level (or a light's intensity)."""

    code: int
    tag: str  # the name written in the QR text
    category: str  # "furniture", "door" or "light"
    kind: str = ""  # our furniture kind (room YAML ``kind``)
    support: float = 0.0
    height: float = 0.0
    intensity: float = 0.0
    main_door: bool = False


def _furniture(code, tag, kind, support, height):
    return LibraryObject(code, tag, "furniture", kind, support, height)


def _door(code, support, main):
    return LibraryObject(code, "Door", "door", "door", support, main_door=main)


def _light(code, intensity):
    return LibraryObject(code, "Light", "light", intensity=intensity)


LIBRARY: dict[int, LibraryObject] = {
    entry.code: entry
    for entry in (
        _furniture(1, "Bed", "bed", 1.2, 0.6),
        _light(2, 5000.0),
        _furniture(3, "Bath", "bath", 0.8, 0.5),
        _furniture(4, "Device", "device", 0.7, 1.5),
        _furniture(5, "Sink-Bath", "sink", 1.1, 0.9),
        _furniture(6, "Bar", "grab_bar", 1.3, 0.9),
        _furniture(7, "Bar-vertical", "grab_bar", 1.1, 0.9),
        _furniture(8, "Sofa", "sofa", 1.1, 0.8),
        _furniture(9, "Toilet", "toilet", 0.7, 0.45),
        _door(10, 0.85, main=False),  # pull, narrow (bathroom)
        _door(11, 0.9, main=True),  # pull, wide (main)
        _furniture(14, "Bed", "bed", 1.2, 0.6),
        _furniture(15, "Bed", "bed", 1.2, 0.6),
        _furniture(16, "Chair-Patient", "chair", 1.2, 0.9),
        _furniture(17, "Chair-Patient", "chair", 1.1, 0.9),
        _furniture(18, "Chair-Patient", "chair", 1.1, 0.9),
        _furniture(19, "Chair-Visitor", "chair", 1.05, 0.9),
        _furniture(20, "Chair-Visitor", "chair", 1.05, 0.9),
        _furniture(21, "Chair-Visitor", "chair", 1.05, 0.9),
        _light(22, 400.0),
        _furniture(23, "Sofa", "sofa", 1.1, 0.8),
        _furniture(24, "Sofa", "sofa", 1.1, 0.8),
        _furniture(25, "Table-Overbed", "table", 0.9, 0.8),
        _furniture(26, "Table-Overbed", "table", 0.9, 0.8),
        _furniture(27, "Table-Occasional", "table", 0.8, 0.6),
        _furniture(28, "Cabinet", "cabinet", 1.1, 1.2),
        _furniture(29, "Stand", "iv_stand", 0.6, 1.8),
        _light(30, 300.0),
        _furniture(32, "Sink", "sink", 1.1, 0.9),
        _furniture(33, "Bath", "seated_bath", 0.9, 0.5),
        _door(34, 0.93, main=False),  # slide, narrow (bathroom)
        _door(35, 0.96, main=True),  # slide, wide (main)
        _door(36, 0.9, main=False),  # push, narrow (bathroom)
        _door(37, 0.93, main=True),  # push, wide (main)
        _door(38, 0.9, main=False),  # pull, wide (bathroom)
    )
}
