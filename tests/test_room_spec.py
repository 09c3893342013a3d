"""Room files: loading, and a clear RoomSpecError (file, field, value) for every kind of bad input."""

import copy
import dataclasses

import numpy as np
import pytest
import yaml

from fallplan import room_path
from fallplan.errors import RoomSpecError
from fallplan.room import load_room, room_from_dict


@pytest.fixture(scope="module")
def room2_data():
    return yaml.safe_load(room_path("room2").read_text())


def test_room2_loads(room2):
    assert room2.name == "room2"
    assert [a.name for a in room2.areas] == ["main_room", "bathroom"]
    assert len(room2.furniture) == 15 and len(room2.walls) == 7 and len(room2.doors) == 2 and len(room2.lights) == 3
    assert room2.goals_of("Bed_R") == {"Toilet": 0.3, "Main Door": 0.7}
    assert room2.place("Toilet").is_sitting_start
    np.testing.assert_allclose(room2.fall_map.size, [10, 10])
    assert room2.robot_starts[0].robot.x == pytest.approx(6.1)


def test_room_is_frozen(room2):
    with pytest.raises(dataclasses.FrozenInstanceError):
        room2.name = "other"
    with pytest.raises(ValueError):
        room2.furniture[0].polygon[0, 0] = 0.0


def test_polygons_are_counter_clockwise(room2):
    from fallplan.room.polygons import signed_area

    assert all(signed_area(f.polygon) > 0 for f in room2.furniture)
    assert all(signed_area(a.polygon) > 0 for a in room2.areas)


def _broken(data, edit):
    data = copy.deepcopy(data)
    edit(data)
    return data


def _set(path, value):
    def edit(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


def _delete(path):
    def edit(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return edit


CASES = [
    ("unknown top key", _set(["colour"], "red"), "colour", "unknown key"),
    ("unknown nested key", _set(["furniture", 0, "weight"], 3), "furniture[0].weight", "unknown key"),
    ("missing key", _delete(["furniture", 2, "support"]), "furniture[2].support", "missing"),
    ("wrong type", _set(["furniture", 1, "height"], "tall"), "furniture[1].height", "finite number"),
    ("list not mapping", _set(["areas", 0], [1, 2]), "areas[0]", "mapping"),
    ("not closed", _set(["doors", 0, "polygon"], [[0, 0], [1, 0], [1, 1], [0, 1]]), "doors[0].polygon", "not closed"),
    (
        "self-intersecting",
        _set(["doors", 1, "polygon"], [[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]),
        "doors[1].polygon",
        "self-intersects",
    ),
    ("zero area", _set(["doors", 1, "polygon"], [[0, 0], [1, 1], [2, 2], [0, 0]]), "doors[1].polygon", "zero area"),
    ("support zero", _set(["furniture", 4, "support"], 0), "furniture[4].support", "> 0"),
    ("intensity negative", _set(["lights", 2, "intensity"], -5), "lights[2].intensity", "> 0"),
    ("priors", _set(["goal_sets", "Bed_R", "Toilet"], 0.4), "goal_sets.Bed_R", "sum to 1"),
    ("unknown goal", _set(["goal_sets", "Bed_R"], {"Kitchen": 1.0}), "goal_sets.Bed_R.Kitchen", "not a place"),
    ("unknown start", _set(["goal_sets", "Kitchen"], {"Toilet": 1.0}), "goal_sets.Kitchen", "not a place"),
    (
        "place in furniture",
        _set(["places", 2, "start", "pose"], [5.5, 5.0, 0.0]),
        "places[2].start.pose",
        "inside furniture",
    ),
    (
        "place outside",
        _set(["places", 0, "goal", "pose"], [1.0, 1.0, 0.0]),
        "places[0].goal.pose",
        "outside every area",
    ),
    ("unknown furniture", _set(["places", 0, "furniture"], "throne"), "places[0].furniture", "unknown furniture"),
    (
        "not a rectangle",
        _set(["furniture", 0, "polygon"], [[0, 0], [1, 0], [1.5, 1], [0, 1], [0, 0]]),
        "furniture[0].polygon",
        "rectangle",
    ),
    ("bool as number", _set(["lights", 0, "intensity"], True), "lights[0].intensity", "finite number"),
    ("duplicate place", lambda d: d["places"].append(copy.deepcopy(d["places"][0])), "places[7].name", "duplicate"),
    ("floor both", _set(["areas", 0, "floor_type"], "tile"), "areas[0]", "exactly one"),
    (
        "floor type",
        lambda d: (d["areas"][1].pop("floor_risk"), d["areas"][1].update(floor_type="lava")),
        "areas[1].floor_type",
        "unknown floor type",
    ),
]


@pytest.mark.parametrize("name, edit, field, words", CASES, ids=[c[0] for c in CASES])
def test_invalid_fields(room2_data, name, edit, field, words):
    with pytest.raises(RoomSpecError) as caught:
        room_from_dict(_broken(room2_data, edit), source="room2.yaml")
    message = str(caught.value)
    assert message.startswith(f"room2.yaml: {field}:"), message
    assert words in message
    assert "\n" not in message


def test_sitting_point_may_lie_on_its_own_furniture(room2_data):
    data = _broken(room2_data, _set(["places", 0, "start", "sitting_point"], [4.7, 2.2]))
    room_from_dict(data)  # on the toilet, the Toilet place's own furniture
    data = _broken(room2_data, _set(["places", 0, "start", "sitting_point"], [5.5, 5.0]))
    with pytest.raises(RoomSpecError, match="not this place's furniture"):
        room_from_dict(data)


@pytest.mark.parametrize(
    "content, words",
    [
        (b"", "empty"),
        (b"# only a comment\n", "empty"),
        (b"- 1\n- 2\n", "mapping"),
        (b"name: [unclosed\n", "invalid YAML at line"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not UTF-8"),
        (b"just a string", "mapping"),
    ],
)
def test_bad_files(tmp_path, content, words):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(RoomSpecError) as caught:
        load_room(path)
    assert str(path) in str(caught.value) and words in str(caught.value)


def test_truncated_file(tmp_path):
    text = room_path("room2").read_text()
    path = tmp_path / "truncated.yaml"
    path.write_text(text[: len(text) // 3])
    with pytest.raises(RoomSpecError) as caught:
        load_room(path)
    assert str(caught.value).startswith(str(path))


def test_missing_file(tmp_path):
    with pytest.raises(RoomSpecError, match="cannot read"):
        load_room(tmp_path / "nowhere.yaml")


def test_yaml_line_is_reported(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nareas:\n  - name: a\n    polygon: [[0, 0], [1, 0]\n")
    with pytest.raises(RoomSpecError, match=r"line \d+"):
        load_room(path)


def test_unknown_place_lookup(room2):
    with pytest.raises(RoomSpecError, match="no place named 'Kitchen'"):
        room2.place("Kitchen")
    with pytest.raises(RoomSpecError, match="no goal set"):
        room2.goals_of("Kitchen")


def test_control_characters_in_keys_keep_the_error_on_one_line(room2_data):
    data = _broken(room2_data, _set(["furniture", 4, "bad\r\nkey"], 1))
    with pytest.raises(RoomSpecError) as caught:
        room_from_dict(data, source="room2.yaml")
    assert "\n" not in str(caught.value) and "\r" not in str(caught.value)
    assert "bad\\r\\nkey" in str(caught.value)


# ---------------------------------------------------------------------------------------------
# Pipeline checks (fallplan.room.checks): what a valid room file can still get wrong


@pytest.fixture(scope="module")
def outboard_data():
    return yaml.safe_load(room_path("outboard").read_text())


def _errors(data):
    from fallplan.room.checks import check_room

    report = check_room(room_from_dict(data, source="test.yaml"))
    return report


def test_the_walker_pose_is_the_grip_not_a_field(outboard_data):
    data = _broken(outboard_data, _set(["robot_starts", 0, "walker"], [3.3, 1.45, 1.5708]))
    with pytest.raises(RoomSpecError, match=r"robot_starts\[0\]\.walker: .*where the robot holds it"):
        room_from_dict(data, source="test.yaml")


def test_the_old_outboard_start_puts_the_walker_into_the_bed(outboard_data):
    data = _broken(outboard_data, _set(["robot_starts", 0, "robot"], [3.3, 0.9, 1.5708]))
    report = _errors(data)
    assert [e.field for e in report.errors] == ["robot_starts[0].robot"]
    assert "walker's footprint" in report.errors[0].message and "'bed'" in report.errors[0].message
    with pytest.raises(RoomSpecError, match=r"test.yaml: robot_starts\[0\]\.robot: .*overlaps furniture 'bed'"):
        report.raise_first()


def test_a_base_off_the_floor(outboard_data):
    report = _errors(_broken(outboard_data, _set(["robot_starts", 1, "robot"], [0.1, 3.0, 0.0])))
    assert report.errors[0].field == "robot_starts[1].robot"
    assert "base's footprint" in report.errors[0].message


def test_a_blocked_goal_is_reported_per_mode(outboard_data):
    # A 0.3 m bathroom door: the patient alone passes (0.2 m needed), not with the walker (0.4 m).
    data = _broken(outboard_data, _set(["walls", 5, "end"], [1.6, 3.8]))
    fields = {e.field: e.message for e in _errors(data).errors}
    assert "goal_sets.Bed_R.Toilet" in fields and "aided clearance 0.2 m" in fields["goal_sets.Bed_R.Toilet"]
    closed = _broken(outboard_data, _set(["walls", 5, "end"], [1.9, 3.8]))
    assert "unaided clearance 0.1 m" in {e.field: e.message for e in _errors(closed).errors}["goal_sets.Bed_R.Toilet"]


def test_a_place_the_walker_never_comes_near(outboard_data):
    # The robot shut in the bathroom behind a door too narrow for it: no walk of the main door is in reach.
    data = _broken(outboard_data, _set(["walls", 5, "end"], [1.4, 3.8]))
    data = _broken(data, _set(["robot_starts"], [{"name": "bathroom", "robot": [0.85, 4.3, 0.0]}]))
    data = _broken(data, _set(["goal_sets", "Chair-Visitor"], {"Bed_L": 1.0}))  # its walks stay in the room
    report = _errors(data)
    messages = {e.field: e.message for e in report.errors}
    chair = [p["name"] for p in outboard_data["places"]].index("Chair-Visitor")
    assert list(messages) == [f"places[{chair}]"]
    assert "cannot bring the walker within the hand-off distance 0.45 m of any walk" in messages[f"places[{chair}]"]


def test_shipped_rooms_pass_with_warnings_only(room2):
    from fallplan.room.checks import check_room

    report = check_room(room2)
    assert report.ok, report.errors
    assert any("Chair-Patient" in w.message for w in report.warnings)  # a place in no goal set


def test_the_checks_use_the_scenarios_handoff_distance():
    from fallplan.room.checks import HANDOFF_DISTANCE_M
    from fallplan.sim.scenario import ScenarioConfig

    assert ScenarioConfig("Bed_R", "none").handoff_distance_m == pytest.approx(HANDOFF_DISTANCE_M)
