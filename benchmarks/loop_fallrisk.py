"""The fall-score rules written as a plain per-cell Python loop (no numpy in the inner loops).

This is the reference the vectorised :class:`fallplan.fallrisk.FallRiskModel` is compared with:
for speed in ``bench_fallrisk.py`` and for agreement in ``tests/test_fallrisk.py``.
"""

from __future__ import annotations

import math


def _inside(polygon, x, y):
    """Strict interior by ray casting; points on an edge are outside."""
    n = len(polygon)
    inside = False
    for k in range(n):
        ax, ay = polygon[k]
        bx, by = polygon[(k + 1) % n]
        if _on_segment(ax, ay, bx, by, x, y):
            return False
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


def _on_segment(ax, ay, bx, by, x, y, tolerance=1e-12):
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x - (ax + t * dx), y - (ay + t * dy)) <= tolerance


def _area_of(room, x, y):
    index = -1
    for k, area in enumerate(room.areas):
        if _inside(area.polygon.tolist(), x, y):
            index = k
    return index


def baseline_grid_loop(room, resolution=0.2):
    """Baseline fall score on the room's fall-map grid, one cell at a time."""
    ox, oy = (float(v) for v in room.fall_map.origin)
    nx = int(round(room.fall_map.size[0] / resolution))
    ny = int(round(room.fall_map.size[1] / resolution))
    furniture = [(f.polygon.tolist(), f.support) for f in room.furniture]
    support_points = []
    for polygon, support in furniture:
        for i in range(nx):
            for j in range(ny):
                if _inside(polygon, ox + i * resolution, oy + j * resolution):
                    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        px, py = ox + (i + di) * resolution, oy + (j + dj) * resolution
                        if not _inside(polygon, px, py):
                            support_points.append((px, py, support, _area_of(room, px, py)))
    walls = [(w.start.tolist(), w.end.tolist()) for w in room.walls]
    lights = [(lamp.position.tolist(), lamp.intensity, _area_of(room, *lamp.position.tolist())) for lamp in room.lights]
    floor_risk = [a.floor_risk for a in room.areas]
    grid = [[0.0] * ny for _ in range(nx)]
    for i in range(nx):
        for j in range(ny):
            x, y = ox + i * resolution, oy + j * resolution
            area = _area_of(room, x, y)
            if area < 0:
                continue
            if any(_inside(polygon, x, y) for polygon, _ in furniture):
                grid[i][j] = 0.1
                continue
            distance, support = 1.5, 1.0
            for px, py, level, point_area in support_points:
                if point_area == area:
                    d = math.sqrt((x - px) ** 2 + (y - py) ** 2)
                    if d < distance:
                        distance, support = d, level
            for (sx, sy), (ex, ey) in walls:
                dx, dy = ex - sx, ey - sy
                t = ((x - sx) * dx + (y - sy) * dy) / (dx * dx + dy * dy)
                fx, fy = x - (sx + t * dx), y - (sy + t * dy)
                d = math.sqrt(fx * fx + fy * fy)
                if 1e-5 <= t <= 1.0 and d < distance:
                    distance, support = d, 1.1
            g = 0.8 if distance <= 0.8 else (0.8 + 0.2 * (distance - 0.8) / 0.7 if distance <= 1.5 else 1.0)
            f_support = g / support
            value = floor_risk[area]
            f_floor = value
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                neighbour = _area_of(room, x + di * resolution, y + dj * resolution)
                neighbour_value = floor_risk[neighbour] if neighbour >= 0 else 0.0
                if neighbour_value != 0 and neighbour_value != value:
                    f_floor *= 1.05
            f_door = 1.0
            for door in room.doors:
                if _inside(door.polygon.tolist(), x, y):
                    f_door = 1.0 / door.support
            intensity = 1.0
            for (lx, ly), power, light_area in lights:
                if light_area == area:
                    d2 = (x - lx) ** 2 + (y - ly) ** 2
                    intensity += 1000.0 if d2 == 0 else power / d2
            f_light = 1.07 if intensity <= 100 else (1.03 if intensity < 500 else 1.0)
            grid[i][j] = f_light * f_floor * f_support * f_door
    return grid
