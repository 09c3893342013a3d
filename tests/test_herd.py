"""The blueprint importer: synthetic blueprints drawn here, and the design study's six when ../shared has them."""

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from fallplan import room_path
from fallplan.cli import main
from fallplan.room import load_room
from fallplan.room.checks import check_room

zxingcpp = pytest.importorskip("zxingcpp", reason="the herd importer needs zxing-cpp (pip install 'fallplan[herd]')")
segno = pytest.importorskip("segno", reason="synthetic blueprints need segno (pip install 'fallplan[test]')")

from fallplan.room import herd  # noqa: E402

HERD_DIR = Path(
    os.environ.get("FALLPLAN_HERD_DIR", Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "herd")
)
PX = 500  # pixels per metre
GREY, CODE_GREY = 155, 144


class Sheet:
    """A blueprint drawn with numpy: black walls, grey outline boxes with a QR code inside."""

    def __init__(self, width_m: float, height_m: float):
        self.pixels = np.full((int(height_m * PX), int(width_m * PX)), 255, np.uint8)
        rows, cols = np.indices(self.pixels.shape)
        self.xy = np.stack([(cols + 0.5) / PX, (rows + 0.5) / PX], axis=-1)

    def wall(self, start, end, thickness=0.1, value=0):
        start, end = np.array(start, float), np.array(end, float)
        d = end - start
        length = np.linalg.norm(d)
        u = d / length
        rel = self.xy - start
        along = rel @ u
        across = rel @ np.array([-u[1], u[0]])
        inside = (along >= -thickness / 2) & (along <= length + thickness / 2) & (np.abs(across) <= thickness / 2)
        self.pixels[inside] = value

    def box(self, text, center, size, yaw_deg=0.0, stroke=0.02):
        yaw = math.radians(yaw_deg)
        u = np.array([math.cos(yaw), math.sin(yaw)])
        v = np.array([-u[1], u[0]])
        rel = self.xy - np.array(center)
        a, b = np.abs(rel @ u), np.abs(rel @ v)
        half = np.array(size) / 2
        outer = (a <= half[0]) & (b <= half[1])
        inner = (a <= half[0] - stroke) & (b <= half[1] - stroke)
        self.pixels[outer & ~inner] = GREY
        code = np.array(segno.make(text, error="m", micro=False).matrix, bool)
        code = np.pad(code, 2)  # a white quiet zone inside the box
        module_px = max(2, min(6, int(0.6 * min(size) * PX / len(code))))
        image = np.where(np.kron(code, np.ones((module_px, module_px), bool)), CODE_GREY, 255).astype(np.uint8)
        image = ndimage.rotate(image, -yaw_deg, order=0, cval=255, reshape=True)
        rows, cols = image.shape
        top = int(round(center[1] * PX - rows / 2))
        left = int(round(center[0] * PX - cols / 2))
        window = self.pixels[top : top + rows, left : left + cols]
        mask = image < 255
        window[mask] = image[mask]
        corners_inner = inner[top : top + rows, left : left + cols]
        window[corners_inner & ~mask] = 255

    def save(self, path):
        from PIL import Image

        Image.fromarray(self.pixels).save(path)
        return path


def _synthetic(tmp_path) -> tuple[Path, dict]:
    """A 4 x 3.2 m room with a bathroom in its top-left corner; returns the PNG and the drawn boxes."""
    sheet = Sheet(5.0, 4.2)
    x0, y0, x1, y1 = 0.5, 0.5, 4.5, 3.7
    for start, end in (
        ((x0, y0), (x1, y0)),
        ((x1, y0), (x1, y1)),
        ((x0, y1), (2.5, y1)),  # the main door is 2.5..3.5
        ((3.5, y1), (x1, y1)),
        ((x0, y0), (x0, y1)),
        ((x0, 1.9), (1.3, 1.9)),  # the bathroom's wall, door 1.3..2.0
        ((2.0, 1.9), (2.2, 1.9)),
        ((2.2, y0), (2.2, 1.9)),
    ):
        sheet.wall(start, end)
    sheet.wall((1.3, 1.9), (2.0, 1.9), thickness=0.03)  # the line across the bathroom door
    sheet.wall((2.5, y1), (3.5, y1), thickness=0.03)
    boxes = {
        "Bed 1": ((3.3, 1.6), (2.0, 0.9), 0.0),
        "Toilet 9": ((0.85, 0.85), (0.5, 0.4), 0.0),
        "Chair-Visitor 19": ((1.2, 3.0), (0.5, 0.5), 30.0),
        "Cabinet 28": ((4.15, 3.2), (0.4, 0.6), 0.0),
        "Light 2": ((2.6, 2.4), (0.2, 0.2), 0.0),
        "Door 11": ((3.0, 3.45), (0.9, 0.35), 0.0),
        "Door 10": ((1.65, 2.1), (0.6, 0.3), 0.0),
    }
    for text, (center, size, yaw) in boxes.items():
        sheet.box(text, center, size, yaw)
    return sheet.save(tmp_path / "synthetic_day.png"), boxes


def test_a_synthetic_blueprint_imports_to_its_drawn_layout(tmp_path):
    png, drawn = _synthetic(tmp_path)
    result = herd.import_herd(png)
    data = result.data
    assert result.counts["furniture"] == 4 and result.counts["doors"] == 2 and result.counts["lights"] == 1
    found = {f["kind"]: f["box"] for f in data["furniture"]}
    for text, kind in (
        ("Bed 1", "bed"),
        ("Toilet 9", "toilet"),
        ("Chair-Visitor 19", "chair"),
        ("Cabinet 28", "cabinet"),
    ):
        center, size, yaw = drawn[text]
        box = found[kind]
        np.testing.assert_allclose(box["center"], center, atol=0.005)
        np.testing.assert_allclose(sorted(box["size"]), sorted(size), atol=0.01)
        turn = math.degrees(box["yaw"]) - yaw
        assert min(abs((turn + 90) % 180 - 90), abs((turn + 90 + 90) % 180 - 90)) < 1.0  # the axes, either way round
    np.testing.assert_allclose(data["lights"][0]["position"], [2.6, 2.4], atol=0.005)
    assert data["lights"][0]["intensity"] == 5000.0
    doors = {d["name"]: d for d in data["doors"]}
    assert doors["main_door"]["support"] == 0.9 and doors["bathroom_door"]["support"] == 0.85
    np.testing.assert_allclose(np.mean(doors["main_door"]["polygon"][:-1], axis=0), [3.0, 3.45], atol=0.005)
    areas = {a["name"]: a for a in data["areas"]}
    assert areas["bathroom"]["floor_risk"] == 1.05 and areas["main_room"]["floor_risk"] == 1.0
    bathroom = np.array(areas["bathroom"]["polygon"])
    assert bathroom[:, 0].max() < 2.3 and bathroom[:, 1].max() < 2.0  # the toilet's region, up to its walls
    walls = [(np.array(w["start"]), np.array(w["end"]), w["thickness"]) for w in data["walls"]]
    assert all(abs(t - 0.1) <= 0.015 for *_, t in walls)  # the thin door lines are not walls
    for start, end in (((0.5, 0.5), (4.5, 0.5)), ((4.5, 0.5), (4.5, 3.7)), ((2.2, 0.5), (2.2, 1.9))):
        assert any(_covers(w, np.array(start), np.array(end)) for w in walls), (start, end)
    names = {p["name"] for p in data["places"]}
    assert {"Bed_L", "Bed_R", "Toilet", "Chair-Visitor", "Main Door"} <= names
    out = tmp_path / "room.yaml"
    herd.write_room_yaml(result, out)
    text = out.read_text()
    assert "# default" in text and text.count("# default: ") >= len(data["places"])
    report = check_room(load_room(out))
    assert report.ok, report.errors


def _covers(wall, start, end, tolerance=0.03) -> bool:
    a, b, _ = wall
    u = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-u[1], u[0]])
    if abs((start - a) @ normal) > tolerance or abs((end - a) @ normal) > tolerance:
        return False
    s = sorted([(start - a) @ u, (end - a) @ u])
    return s[0] >= -0.1 and s[1] <= np.linalg.norm(b - a) + 0.1 and s[1] - s[0] > 0.5


def test_unknown_and_unboxed_tags_are_errors_naming_the_tag(tmp_path, capsys):
    sheet = Sheet(3.0, 3.0)
    for start, end in (
        ((0.5, 0.5), (2.5, 0.5)),
        ((2.5, 0.5), (2.5, 2.5)),
        ((2.5, 2.5), (0.5, 2.5)),
        ((0.5, 2.5), (0.5, 0.5)),
    ):
        sheet.wall(start, end)
    sheet.box("Bed 99", (1.5, 1.5), (1.0, 0.6))
    png = sheet.save(tmp_path / "unknown.png")
    with pytest.raises(herd.HerdImportError, match=r"tag 'Bed 99'.*code 99 is not in the object library"):
        herd.import_herd(png)
    out = tmp_path / "room.yaml"
    assert main(["room", "import-herd", str(png), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "Bed 99" in err[0] and str(png) in err[0]
    assert not out.exists()
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    assert main(["room", "import-herd", str(tmp_path / "broken.png"), "--out", str(out)]) == 2
    assert "broken.png" in capsys.readouterr().err and not out.exists()


def _herd_files():
    if not (HERD_DIR / "Room-2-Inboard-Footwall_day.png").is_file():
        pytest.skip(
            f"the design study's blueprints are not at {HERD_DIR} (they ship in ../shared; or set FALLPLAN_HERD_DIR)"
        )
    return sorted(HERD_DIR.glob("*_day.png"))


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    files = _herd_files()
    out = tmp_path_factory.mktemp("herd")
    rooms = {}
    for png in files:
        night = png.with_name(png.name.replace("_day", "_night"))
        began = time.perf_counter()
        result = herd.import_herd(png, night if night.is_file() else None)
        seconds = time.perf_counter() - began
        path = out / f"{png.stem}.yaml"
        herd.write_room_yaml(result, path)
        rooms[png.stem] = (result, path, seconds)
    return rooms


def test_the_six_designs_import_and_pass_room_check(imported):
    assert len(imported) >= 5
    for name, (result, path, _) in imported.items():
        report = check_room(load_room(path))
        assert report.ok, (name, report.errors)
        assert result.counts["furniture"] > 5 and result.counts["doors"] >= 2 and result.counts["walls"] >= 4, name


def test_room2_import_matches_room2_yaml(imported):
    result, _, _ = imported["Room-2-Inboard-Footwall_day"]
    ours = load_room(room_path("room2"))
    data = result.data
    assert (len(data["furniture"]), len(data["doors"]), len(data["lights"])) == (15, 2, 3)
    theirs = [f.polygon.mean(axis=0) for f in ours.furniture]
    for item in data["furniture"]:
        assert np.min(np.linalg.norm(np.array(theirs) - item["box"]["center"], axis=1)) <= 0.02, item["name"]
    for light in data["lights"]:
        assert np.min([np.linalg.norm(light["position"] - other.position) for other in ours.lights]) <= 0.02
    main_door = next(d for d in data["doors"] if d["name"] == "main_door")
    np.testing.assert_allclose(
        np.mean(main_door["polygon"][:-1], axis=0), ours.doors[1].polygon.mean(axis=0), atol=0.02
    )
    assert len(result.night_lights) == 1 and result.night_lights[0]["intensity"] in (300.0, 400.0)
