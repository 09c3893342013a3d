"""Import a design-study blueprint (a PNG with QR-tagged furniture) as a room YAML file.

A blueprint is a 10 x 10 m sheet at 500 px per metre; planner frame x = column / 500,
y = row / 500. Walls are black strokes; every object, door and light is a grey outline box with a
QR code inside it whose text is ``"<Name> <code>"`` (:mod:`fallplan.room.herd_library`).

What the importer reads:

- each tag's box: the grey outline around its code (a connected component of grey pixels, its
  minimum-area rectangle; boxes that touch are split by their interiors);
- walls: the medial axis of the thick black strokes, cut into straight segments (any angle);
- areas: the floor enclosed by the black lines; the region holding the toilet is the bathroom;
- lights: the day image's light boxes, a night image's in a second file.

What no blueprint holds is written as a marked default (a ``# default`` comment): places at the
bed's sides, chairs, toilet, sinks and the main door, goal sets, a robot start near the main door.
Defaults that fail the pipeline checks are left out (and say so). Needs the optional ``zxing-cpp``
(``pip install 'fallplan[herd]'``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull

from fallplan.errors import FallplanError
from fallplan.room import polygons
from fallplan.room.herd_library import BATHROOM_FLOOR_RISK, LIBRARY, MAIN_ROOM_FLOOR_RISK, LibraryObject

PX_PER_M = 500.0
#: Grey levels of outlines and codes lie strictly between these (black walls below, paper above).
BLACK_BELOW, PAPER_ABOVE = 60, 235
#: Working scale for walls and areas (full-resolution pixels per coarse pixel: 1 cm).
COARSE = 5
#: Shortest wall segment kept (m) and the largest gap (m) a segment may bridge (a junction, never a door).
MIN_WALL_M, MAX_WALL_GAP_M = 0.12, 0.2
#: A stroke is a wall when at least this share of the typical (length-weighted median) wall thickness.
WALL_THICKNESS_SHARE = 0.6
#: Smallest enclosed region that counts as a floor area (m^2).
MIN_AREA_M2 = 1.0
#: Defaults: how far from furniture a patient stands (m), and the robot's search around the main door.
STAND_OFF_M = 0.3
_TAG = re.compile(r"^\s*(?P<name>[A-Za-z][A-Za-z -]*?)\s+(?P<code>\d+)\s*$")


class HerdImportError(FallplanError):
    """A blueprint could not be read: the message names the file and the tag."""


@dataclass(frozen=True)
class Tag:
    """One decoded QR code: its text, library entry and corners (4, 2) in pixels (column, row)."""

    text: str
    entry: LibraryObject
    corners: np.ndarray

    @property
    def name(self) -> str:
        """The name printed in the tag (``Sink`` and ``Sink-Bath`` carry each other's codes)."""
        return self.text.split()[0] if self.text.split() else self.entry.tag

    @property
    def center(self) -> np.ndarray:
        return self.corners.mean(axis=0)


@dataclass
class Box:
    """A tag's outline box in metres: centre (2,), size (2,) and yaw (rad) in the planner frame."""

    tag: Tag
    center: np.ndarray
    size: np.ndarray
    yaw: float

    @property
    def corners(self) -> np.ndarray:
        return polygons.box_corners(self.center, self.size, self.yaw)


@dataclass
class HerdImport:
    """The imported room as a mapping (the room YAML), with the comments marking its defaults."""

    data: dict
    comments: dict = field(default_factory=dict)  # (section, index or None) -> comment text
    notes: list[str] = field(default_factory=list)
    night_lights: list | None = None

    @property
    def counts(self) -> dict:
        return {k: len(self.data.get(k, [])) for k in ("furniture", "doors", "lights", "walls", "places")}


# ---------------------------------------------------------------------------------------------
# Reading the image


def read_gray(path: str | Path) -> np.ndarray:
    """The blueprint as 8-bit grey levels (rows, columns)."""
    from PIL import Image, UnidentifiedImageError  # matplotlib's image library

    try:
        with Image.open(path) as image:
            pixels = np.asarray(image.convert("RGB") if image.mode not in ("L", "RGB") else image)
    except (OSError, ValueError, UnidentifiedImageError) as error:
        raise HerdImportError(f"{path}: cannot read the image ({error})") from None
    if pixels.ndim == 2:
        return pixels
    if np.array_equal(pixels[..., 0], pixels[..., 1]) and np.array_equal(pixels[..., 0], pixels[..., 2]):
        return np.ascontiguousarray(pixels[..., 0])
    return np.round(pixels[..., :3] @ np.array([0.299, 0.587, 0.114])).astype(np.uint8)


def decode_tags(gray: np.ndarray, source: str) -> list[Tag]:
    """Every QR code of the image, checked against the object library."""
    try:
        import zxingcpp
    except ImportError:
        raise HerdImportError("reading blueprints needs zxing-cpp: pip install 'fallplan[herd]'") from None
    tags = []
    for result in zxingcpp.read_barcodes(gray, formats=zxingcpp.BarcodeFormat.QRCode):
        text = result.text
        match = _TAG.match(text)
        p = result.position
        corners = np.array([[q.x, q.y] for q in (p.top_left, p.top_right, p.bottom_right, p.bottom_left)], float)
        where = np.round(corners.mean(axis=0) / PX_PER_M, 2).tolist()
        if match is None:
            raise HerdImportError(f"{source}: tag {text!r} at {where} m: expected '<Name> <code>'")
        code = int(match["code"])
        if code not in LIBRARY:
            raise HerdImportError(f"{source}: tag {text!r} at {where} m: code {code} is not in the object library")
        entry = LIBRARY[code]
        name = match["name"].strip()
        if name != entry.tag and {name, entry.tag} != {"Sink", "Sink-Bath"}:
            raise HerdImportError(
                f"{source}: tag {text!r} at {where} m: code {code} is a {entry.tag!r} in the object library"
            )
        tags.append(Tag(text, entry, corners))
    if not tags:
        raise HerdImportError(f"{source}: no QR-tagged objects found")
    return tags


# ---------------------------------------------------------------------------------------------
# Boxes


def object_boxes(gray: np.ndarray, tags: list[Tag], source: str) -> list[Box]:
    """The grey outline box of every tag.

    The outlines are the grey pixels outside the codes (thin black lines crossing them bridged);
    a tag's outline is the smallest outline component whose filled shape holds the code. A box
    alone in its outline is that outline's minimum-area rectangle; boxes whose outlines touch are
    each the rectangle around their own interior, grown by the outline's width.
    """
    window, gray = _content_window(gray)
    origin = np.array([window[1].start, window[0].start], float)
    tags_here = [Tag(t.text, t.entry, t.corners - origin) for t in tags]
    black = gray < BLACK_BELOW
    grey = (gray >= BLACK_BELOW) & (gray <= PAPER_ABOVE)
    thick = _thick(black)
    near_grey = ndimage.maximum_filter(grey.astype(np.uint8), size=21).astype(bool)  # bridges lines up to 2 cm
    outline = (grey | (black & ~thick & near_grey)) & ~ndimage.binary_dilation(thick, iterations=2)
    codes = np.zeros_like(outline)
    for tag in tags_here:
        _fill_quad(codes, _grown(tag.corners, 1.08))
    outline &= ~codes
    labels, _ = ndimage.label(outline, structure=np.ones((3, 3), bool))
    slices = ndimage.find_objects(labels)
    owners = {}
    for index, tag in enumerate(tags_here):
        owners.setdefault(_enclosing(labels, slices, tag, source), []).append(index)
    boxes: list[Box | None] = [None] * len(tags)
    widths, shared = [], []
    for label, members in owners.items():
        box_window = slices[label - 1]
        component = labels[box_window] == label
        offset = np.array([box_window[1].start, box_window[0].start])
        if len(members) == 1:
            boxes[members[0]] = _outer_box(component, offset, tags[members[0]], origin)
            widths.append(_stroke_width(component, boxes[members[0]]))
        else:
            shared.append((component, offset, members))
    stroke = float(np.median(widths)) if widths else 10.0
    for component, offset, members in shared:
        for index, box in zip(
            members, _split_boxes(component, offset, [tags_here[i] for i in members], stroke, source)
        ):
            boxes[index] = Box(tags[index], box.center + origin / PX_PER_M, box.size, box.yaw)
    return boxes


def _content_window(gray: np.ndarray):
    """The part of the sheet that holds the drawing (with a margin), and that part."""
    rows, cols = np.nonzero(gray <= PAPER_ABOVE)
    margin = 20
    window = (
        slice(max(rows.min() - margin, 0), rows.max() + margin + 1),
        slice(max(cols.min() - margin, 0), cols.max() + margin + 1),
    )
    return window, gray[window]


def _grown(corners: np.ndarray, factor: float) -> np.ndarray:
    center = corners.mean(axis=0)
    return center + factor * (corners - center)


def _enclosing(labels, slices, tag: Tag, source: str) -> int:
    """The smallest outline component whose filled shape holds the tag's centre."""
    column, row = np.round(tag.center).astype(int)
    best, best_area = None, np.inf
    for label, window in enumerate(slices, start=1):
        if window is None or not (
            window[0].start <= row < window[0].stop and window[1].start <= column < window[1].stop
        ):
            continue
        area = (window[0].stop - window[0].start) * (window[1].stop - window[1].start)
        if area >= best_area:
            continue
        filled = ndimage.binary_fill_holes(labels[window] == label)
        if filled[row - window[0].start, column - window[1].start]:
            best, best_area = label, area
    if best is None:
        where = np.round(tag.center / PX_PER_M, 2).tolist()
        raise HerdImportError(
            f"{source}: tag {tag.text!r} near {where} m (in the drawing): no grey outline box around it"
        )
    return best


def _thick(black: np.ndarray, width_m: float = 0.05) -> np.ndarray:
    """Black strokes at least ``width_m`` thick (walls), without the thinner door lines and swings."""
    size = int(round(width_m * PX_PER_M))
    opened = ndimage.maximum_filter(ndimage.minimum_filter(black.astype(np.uint8), size=size), size=size)
    return opened.astype(bool)


def _fill_quad(mask: np.ndarray, corners: np.ndarray) -> None:
    """Set the pixels inside a convex quadrilateral (pixel coordinates: column, row)."""
    lower = np.maximum(np.floor(corners.min(axis=0)).astype(int), 0)
    upper = np.minimum(np.ceil(corners.max(axis=0)).astype(int) + 1, mask.shape[::-1])
    cols, rows = np.meshgrid(np.arange(lower[0], upper[0]), np.arange(lower[1], upper[1]))
    sides = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        sides.append((b[0] - a[0]) * (rows - a[1]) - (b[1] - a[1]) * (cols - a[0]))
    sides = np.array(sides)
    inside = np.all(sides >= 0, axis=0) | np.all(sides <= 0, axis=0)
    mask[rows[inside], cols[inside]] = True


def _min_area_rectangle(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, size (along the first axis, then the second) and angle of the smallest enclosing rectangle."""
    hull = points[ConvexHull(points).vertices]
    best = None
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        angle = math.atan2(b[1] - a[1], b[0] - a[0])
        c, s = math.cos(angle), math.sin(angle)
        local = hull @ np.array([[c, -s], [s, c]])
        low, high = local.min(axis=0), local.max(axis=0)
        area = np.prod(high - low)
        if best is None or area < best[0]:
            middle = (low + high) / 2
            best = (area, np.array([c * middle[0] - s * middle[1], s * middle[0] + c * middle[1]]), high - low, angle)
    _, center, size, angle = best
    return center, size, angle


def _to_box(tag: Tag, center_px, size_px, angle) -> Box:
    size = np.asarray(size_px, float) + 1.0  # pixel centres to pixel edges
    if size[1] > size[0]:  # the box x axis along the longer side
        size, angle = size[::-1], angle + math.pi / 2
    angle = (angle + math.pi / 2) % math.pi - math.pi / 2
    return Box(tag, (np.asarray(center_px) + 0.5) / PX_PER_M, size / PX_PER_M, float(angle))


def _outer_box(component: np.ndarray, offset, tag: Tag, origin) -> Box:
    rows, cols = np.nonzero(component)
    points = np.column_stack([cols, rows]).astype(float) + offset + origin
    center, size, angle = _min_area_rectangle(points)
    return _to_box(tag, center, size, angle)


def _stroke_width(stroke_pixels: np.ndarray, box: Box) -> float:
    """Outline width (px) from its pixel count and the box: n = L W - (L - 2w)(W - 2w)."""
    length, width = box.size * PX_PER_M
    n = float(stroke_pixels.sum())
    disc = (length + width) ** 2 - 4 * n
    return ((length + width) - math.sqrt(max(disc, 0.0))) / 4


def _split_boxes(component, offset, members: list[Tag], stroke: float, source: str) -> list[Box]:
    """Boxes whose outlines touch: each box is its interior (the holes next to its code) grown by the stroke."""
    holes, count = ndimage.label(ndimage.binary_fill_holes(component) & ~component)
    if count == 0:
        raise HerdImportError(f"{source}: tags {[t.text for t in members]}: their outlines cannot be told apart")
    centres = np.array(ndimage.center_of_mass(np.ones_like(holes), holes, range(1, count + 1)))[:, ::-1] + offset
    owner = np.argmin(np.linalg.norm(centres[:, None] - np.array([t.center for t in members])[None], axis=2), axis=1)
    grown = ndimage.binary_dilation(holes > 0, iterations=1)
    boxes = []
    for k, tag in enumerate(members):
        mine = np.isin(holes, 1 + np.flatnonzero(owner == k))
        quad = np.zeros_like(component)
        _fill_quad(quad, tag.corners - offset)
        region = (mine | quad) & (grown | quad)
        if not region.any():
            raise HerdImportError(f"{source}: tag {tag.text!r}: no outline box of its own")
        rows, cols = np.nonzero(region)
        center, size, angle = _min_area_rectangle(np.column_stack([cols, rows]).astype(float) + offset)
        boxes.append(_to_box(tag, center, size + 2 * stroke, angle))
    return boxes


# ---------------------------------------------------------------------------------------------
# Walls and areas (at the coarse scale)


def _coarse(mask: np.ndarray, reduce: str) -> np.ndarray:
    rows, cols = (n // COARSE * COARSE for n in mask.shape)
    blocks = mask[:rows, :cols].reshape(rows // COARSE, COARSE, cols // COARSE, COARSE)
    return blocks.any(axis=(1, 3)) if reduce == "any" else blocks.mean(axis=(1, 3)) > 0.5


def wall_segments(thick: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Straight wall segments (start, end in metres, thickness) along the thick black strokes.

    ``thick``: the coarse strokes (:func:`coarse_strokes`). Strokes much thinner than the walls
    (the lines drawn across door openings) are left out.
    """
    distance = ndimage.distance_transform_edt(thick)
    ridge = thick & (distance >= ndimage.maximum_filter(distance, size=3)) & (distance >= 1.0)
    rows, cols = np.nonzero(ridge)
    radius = distance[rows, cols]
    if len(radius) == 0:
        return []
    wide = radius >= WALL_THICKNESS_SHARE * np.median(radius)  # door lines join walls: not their points
    rows, cols, radius = rows[wide], cols[wide], radius[wide]
    points = np.column_stack([cols, rows]).astype(float) + 0.5
    scale = COARSE / PX_PER_M
    segments = []
    angles = np.deg2rad(np.arange(0.0, 180.0, 0.5))
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    alive = np.ones(len(points), bool)
    min_points = MIN_WALL_M / scale
    while alive.sum() >= min_points:
        active = points[alive]
        rho = active @ normals.T  # (P, angles)
        offset = rho.min()
        bins = np.floor(rho - offset).astype(int)
        votes = np.zeros((bins.max() + 2, len(angles)), int)
        for k in range(len(angles)):
            votes[:, k] = np.bincount(bins[:, k], minlength=votes.shape[0])
        votes = votes[:-1] + votes[1:]  # two-bin windows: a 2-px wide band
        b, k = np.unravel_index(np.argmax(votes), votes.shape)
        if votes[b, k] < min_points:
            break
        inliers = np.flatnonzero(alive)[(bins[:, k] == b) | (bins[:, k] == b + 1)]
        alive[inliers] = False
        segments.extend(_runs(points[inliers], radius[inliers], scale))
    if not segments:
        return []
    lengths = np.array([np.linalg.norm(b - a) for a, b, _ in segments])
    thickness = np.array([t for _, _, t in segments])
    order = np.argsort(thickness)
    typical = thickness[order][np.searchsorted(np.cumsum(lengths[order]), 0.5 * lengths.sum())]
    return [segment for segment in segments if segment[2] >= WALL_THICKNESS_SHARE * typical]


def coarse_strokes(black: np.ndarray) -> np.ndarray:
    """Black strokes at the coarse scale: walls and the lines across doorways (not the thin swings)."""
    return ndimage.binary_opening(_coarse(black, "mean"), structure=np.ones((2, 2), bool))


def _runs(points, radius, scale):
    """Straight runs of ridge points along their best-fit line, split at gaps."""
    center = points.mean(axis=0)
    direction = np.linalg.svd(points - center, full_matrices=False)[2][0]
    t = (points - center) @ direction
    order = np.argsort(t)
    t, points, radius = t[order], points[order], radius[order]
    cuts = np.flatnonzero(np.diff(t) > MAX_WALL_GAP_M / scale) + 1
    runs = []
    for part in np.split(np.arange(len(t)), cuts):
        if (t[part[-1]] - t[part[0]]) * scale < MIN_WALL_M:
            continue
        piece = points[part]
        middle = piece.mean(axis=0)
        along = np.linalg.svd(piece - middle, full_matrices=False)[2][0]
        s = (piece - middle) @ along
        half = float(np.median(radius[part]))  # the ridge's distance to the stroke's edge
        start, end = middle + (s.min() - half) * along, middle + (s.max() + half) * along
        runs.append((start * scale, end * scale, max(2 * half - 1.0, 1.0) * scale))
    return runs


def floor_regions(lines: np.ndarray) -> list[np.ndarray]:
    """Masks (coarse) of the regions enclosed by black lines, at least ``MIN_AREA_M2``, largest first."""
    labels, count = ndimage.label(~lines)
    border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
    sizes = ndimage.sum(np.ones_like(labels), labels, range(1, count + 1))
    cell = (COARSE / PX_PER_M) ** 2
    keep = [k + 1 for k in np.argsort(-sizes) if k + 1 not in border and sizes[k] * cell >= MIN_AREA_M2]
    return [labels == k for k in keep]


def region_polygon(mask: np.ndarray, tolerance_px: float = 1.5) -> np.ndarray:
    """The outer boundary of a coarse mask as a simplified polygon in metres (counter-clockwise, open)."""
    import contourpy

    padded = np.pad(mask.astype(float), 1)
    lines = contourpy.contour_generator(z=padded).lines(0.5)
    outer = max(lines, key=len) - 1.0 + 0.5  # back to coarse pixel coordinates (column, row) of edges
    simplified = _douglas_peucker(outer[:-1] if np.allclose(outer[0], outer[-1]) else outer, tolerance_px)
    vertices = simplified * COARSE / PX_PER_M
    return vertices if polygons.signed_area(vertices) > 0 else vertices[::-1]


def _douglas_peucker(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Simplify a closed polyline (without the repeated vertex)."""
    far = int(np.argmax(np.linalg.norm(points - points[0], axis=1)))
    halves = [np.vstack([points[: far + 1]]), np.vstack([points[far:], points[:1]])]
    out = []
    for half in halves:
        out.append(_dp_open(half, tolerance)[:-1])
    return np.vstack(out)


def _dp_open(points: np.ndarray, tolerance: float) -> np.ndarray:
    keep = np.zeros(len(points), bool)
    keep[[0, -1]] = True
    stack = [(0, len(points) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        d = b - a
        length = np.linalg.norm(d)
        rel = points[i + 1 : j] - a
        dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / length if length > 0 else np.linalg.norm(rel, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return points[keep]


# ---------------------------------------------------------------------------------------------
# The room


def import_herd(day: str | Path, night: str | Path | None = None) -> HerdImport:
    """Read a day blueprint (and optionally its night version) into a room mapping.

    Raises
    ------
    HerdImportError
        When the image cannot be read, a tag is not in the object library or has no outline box.
    """
    day = Path(day)
    gray = read_gray(day)
    tags = decode_tags(gray, str(day))
    boxes = object_boxes(gray, tags, str(day))
    strokes = coarse_strokes(gray < BLACK_BELOW)
    walls = wall_segments(strokes)
    regions = floor_regions(strokes)
    if not regions:
        raise HerdImportError(f"{day}: no floor enclosed by walls found")
    result = HerdImport({"name": day.stem.removesuffix("_day"), "description": f"Imported from {day.name}."})
    furniture = _furniture_entries(boxes)
    result.data["areas"] = _areas(regions, furniture, str(day))
    result.data["furniture"] = furniture
    result.data["walls"] = [{"start": _r(a), "end": _r(b), "thickness": round(float(t), 3)} for a, b, t in walls]
    result.data["doors"] = _door_entries(boxes)
    result.data["lights"] = _light_entries(boxes)
    if night is not None:
        night = Path(night)
        night_gray = read_gray(night)
        night_tags = [t for t in decode_tags(night_gray, str(night)) if t.entry.category == "light"]
        result.night_lights = _light_entries(object_boxes(night_gray, night_tags, str(night)))
    from fallplan.room.herd_defaults import add_defaults

    add_defaults(result, str(day))
    return result


def _r(values, digits: int = 4) -> list[float]:
    return [round(float(v), digits) for v in values]


def _box_entry(box: Box) -> dict:
    return {"center": _r(box.center), "size": _r(box.size), "yaw": round(box.yaw, 5)}


def _furniture_entries(boxes: list[Box]) -> list[dict]:
    entries, seen = [], {}
    for box in sorted((b for b in boxes if b.tag.entry.category == "furniture"), key=lambda b: tuple(b.center)):
        entry = box.tag.entry
        base = box.tag.name.lower().replace("-", "_")
        seen[base] = seen.get(base, 0) + 1
        entries.append(
            {
                "name": f"{base}_{seen[base]}",
                "kind": entry.kind,
                "height": entry.height,
                "support": entry.support,
                "box": _box_entry(box),
            }
        )
    for base, count in seen.items():  # a lone object keeps its plain name
        if count == 1:
            for e in entries:
                if e["name"] == f"{base}_1":
                    e["name"] = base
    return entries


def _door_entries(boxes: list[Box]) -> list[dict]:
    doors, count = [], {"main_door": 0, "bathroom_door": 0}
    for box in sorted((b for b in boxes if b.tag.entry.category == "door"), key=lambda b: tuple(b.center)):
        kind = "main_door" if box.tag.entry.main_door else "bathroom_door"
        count[kind] += 1
        corners = box.corners
        doors.append(
            {
                "name": kind if count[kind] == 1 else f"{kind}_{count[kind]}",
                "support": box.tag.entry.support,
                "polygon": [_r(c) for c in [*corners, corners[0]]],
            }
        )
    return doors


def _light_entries(boxes: list[Box]) -> list[dict]:
    lights = [b for b in boxes if b.tag.entry.category == "light"]
    return [
        {"position": _r(b.center), "intensity": b.tag.entry.intensity}
        for b in sorted(lights, key=lambda b: tuple(b.center))
    ]


def _areas(regions: list[np.ndarray], furniture: list[dict], source: str) -> list[dict]:
    """The whole suite as the main room (walls and doorways included), then the toilet's region as the bathroom."""
    suite = np.zeros_like(regions[0])
    for region in regions:
        suite |= region
    closing = 12  # coarse px: closes interior walls and doorway lines
    suite = ndimage.binary_fill_holes(ndimage.binary_closing(np.pad(suite, closing), iterations=closing))[
        closing:-closing, closing:-closing
    ]
    areas = [{"name": "main_room", "floor_risk": MAIN_ROOM_FLOOR_RISK, "polygon": _closed(region_polygon(suite))}]
    toilets = [f["box"]["center"] for f in furniture if f["kind"] == "toilet"]
    for region in regions:
        column, row = (np.array(toilets[0]) * PX_PER_M / COARSE).astype(int) if toilets else (-1, -1)
        if toilets and 0 <= row < region.shape[0] and 0 <= column < region.shape[1] and region[row, column]:
            grown = ndimage.binary_dilation(region, iterations=3)  # to the middle of the walls around it
            areas.append(
                {"name": "bathroom", "floor_risk": BATHROOM_FLOOR_RISK, "polygon": _closed(region_polygon(grown))}
            )
    return areas


def _closed(vertices: np.ndarray) -> list[list[float]]:
    points = [_r(v, 3) for v in vertices]
    return [*points, points[0]]


# ---------------------------------------------------------------------------------------------
# Writing


def write_room_yaml(result: HerdImport, out: str | Path, lights: list | None = None, note: str = "") -> None:
    """Write the import as a room YAML file (atomically), each default marked with a ``# default`` comment."""
    import yaml

    from fallplan.io import atomic_path

    def flow(value) -> str:
        return (
            yaml.safe_dump(_plain(value), default_flow_style=True, width=10_000, sort_keys=False)
            .strip()
            .removesuffix("...")
            .strip()
        )

    data = result.data
    lines = [
        f"# Imported by fallplan room import-herd from {data['description'].removeprefix('Imported from ')}",
        "# Read from the drawing: areas, furniture, walls, doors, lights. Marked '# default': what no blueprint holds.",
    ]
    lines += [f"# {note}" for note in ([note] if note else []) + result.notes]
    lines += [f"name: {flow(data['name'])}", f"description: {flow(data['description'])}"]
    lines.append("areas:   # the main room spans the whole suite; the bathroom (holding the toilet) is listed last")
    lines += [f"  - {flow(a)}" for a in data["areas"]]
    lines.append("furniture:   # kind and height are the library's defaults; support levels are the library's")
    lines += [f"  - {flow(f)}" for f in data["furniture"]]
    lines.append("walls:" if data["walls"] else "walls: []")
    lines += [f"  - {flow(w)}" for w in data["walls"]]
    lines.append("doors:" if data["doors"] else "doors: []")
    lines += [f"  - {flow(d)}" for d in data["doors"]]
    chosen = data["lights"] if lights is None else lights
    lines.append("lights:" if chosen else "lights: []")
    lines += [f"  - {flow(light)}" for light in chosen]
    lines.append("places:   # default: no blueprint holds places")
    for i, place in enumerate(data["places"]):
        lines.append(f"  - {flow(place)}   # {result.comments.get(('places', i), 'default')}")
    lines.append("goal_sets:   # default: from every place to every other, equally likely")
    for start, goals in data["goal_sets"].items():
        lines.append(f"  {flow(start)}: {flow(goals)}")
    lines.append("robot_starts:   # default: the free base pose nearest to the main door (walker in its grip)")
    lines += [f"  - {flow(r)}" for r in data["robot_starts"]]
    with atomic_path(out) as temporary:
        temporary.write_text("\n".join(lines) + "\n")


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
