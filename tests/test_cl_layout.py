"""The electrode layout: the default file, and every rule a user's layout file must keep."""
import json

import pytest

from cl_bridge.layout import ElectrodeLayout, LayoutError, layout_from_dict, load_layout
from stim_encoder.encoding import ELECTRODES

GROUND_AND_REFERENCE = (0, 4, 7, 56, 63)


def default_data():
    return json.loads(json.dumps({"electrodes": load_layout().electrodes, "motor": load_layout().motor}))


def write(tmp_path, data, name="layout.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_default_layout_has_8_plus_8_stimulable_electrodes_and_two_motor_regions():
    layout = load_layout()
    assert set(layout.electrodes) == {f"s{i}" for i in range(8)} | {f"p{i}" for i in range(8)}
    assert all(len(chans) == 1 for chans in layout.electrodes.values())
    assert len(layout.stimulable_channels) == 16
    assert set(layout.motor) == {"up", "down"}
    assert len(layout.motor["up"]) == len(layout.motor["down"]) == 8
    used = layout.stimulable_channels | set(layout.motor["up"]) | set(layout.motor["down"])
    assert len(used) == 32  # no channel has two roles
    assert used.isdisjoint(GROUND_AND_REFERENCE)


def test_default_layout_is_the_drawn_grid():
    """docs/cl_bridge.md draws it: s up column 3, p up column 4 (channel = column * 8 + row, row 0 at the
    bottom), "up" = rows 4-7 and "down" = rows 0-3 of columns 1 and 6."""
    layout = load_layout()
    for i in range(8):
        assert layout.electrodes[f"s{i}"] == (3 * 8 + i,)
        assert layout.electrodes[f"p{i}"] == (4 * 8 + i,)
    assert sorted(layout.motor["up"]) == [12, 13, 14, 15, 52, 53, 54, 55]
    assert sorted(layout.motor["down"]) == [8, 9, 10, 11, 48, 49, 50, 51]


def test_empty_path_means_the_default_layout():
    assert load_layout("") == load_layout(None) == load_layout()


def test_a_user_file_with_the_default_content_loads(tmp_path):
    data = default_data()
    data["description"] = "my rig"
    assert load_layout(write(tmp_path, data)) == load_layout()


@pytest.mark.parametrize("channel, role", [(0, "ground"), (7, "ground"), (56, "ground"), (63, "ground"),
                                           (4, "reference")])
def test_a_layout_file_with_a_ground_or_reference_channel_is_refused_clearly(tmp_path, channel, role):
    data = default_data()
    data["electrodes"]["s2"] = [channel]
    path = write(tmp_path, data)
    with pytest.raises(LayoutError) as e:
        load_layout(path)
    message = str(e.value)
    assert "\n" not in message
    assert str(path) in message and "electrode s2" in message and f"ch {channel}" in message and role in message


def test_a_motor_region_on_a_ground_channel_is_refused(tmp_path):
    data = default_data()
    data["motor"]["down"] = [8, 56]
    with pytest.raises(LayoutError, match="motor region 'down'.*ch 56.*ground"):
        load_layout(write(tmp_path, data))


@pytest.mark.parametrize("change, message", [
    (lambda d: d["electrodes"].__setitem__("s3", [64]), "outside 0..63"),
    (lambda d: d["electrodes"].__setitem__("s3", [-1]), "outside 0..63"),
    (lambda d: d["electrodes"].__setitem__("s3", [27.0]), "not an integer"),
    (lambda d: d["electrodes"].__setitem__("s3", [True]), "not an integer"),
    (lambda d: d["electrodes"].__setitem__("s3", []), "non-empty list"),
    (lambda d: d["electrodes"].__setitem__("s3", 27), "non-empty list"),
    (lambda d: d["electrodes"].__setitem__("s3", [27, 27]), "twice"),
    (lambda d: d["electrodes"].__setitem__("s3", [26]), "used by both electrode s2 and electrode s3"),
    (lambda d: d["electrodes"].__setitem__("p0", [12]), "used by both electrode p0 and motor region 'up'"),
    (lambda d: d["motor"].__setitem__("down", [12]), "used by both motor region 'up' and motor region 'down'"),
    (lambda d: d["electrodes"].pop("p7"), "missing \\['p7'\\]"),
    (lambda d: d["electrodes"].__setitem__("s8", [40]), "unknown \\['s8'\\]"),
    (lambda d: d["motor"].pop("up"), "regions \\['up', 'down'\\]"),
    (lambda d: d["motor"].__setitem__("left", [40]), "regions"),
    (lambda d: d.pop("motor"), "no 'motor'"),
    (lambda d: d.__setitem__("electrode", {}), "unknown keys \\['electrode'\\]"),
])
def test_a_broken_layout_file_is_refused_with_one_line(tmp_path, change, message):
    data = default_data()
    change(data)
    with pytest.raises(LayoutError, match=message) as e:
        load_layout(write(tmp_path, data))
    assert "\n" not in str(e.value) and "layout.json" in str(e.value)


def test_missing_file_and_bad_json_are_one_line_errors(tmp_path):
    with pytest.raises(LayoutError, match="nope.json: cannot be read"):
        load_layout(tmp_path / "nope.json")
    with pytest.raises(LayoutError, match=r"not valid JSON \(line 1, column 2"):
        load_layout(write(tmp_path, "{electrodes"))
    with pytest.raises(LayoutError, match="must be a JSON object"):
        load_layout(write(tmp_path, "[1, 2]"))
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00{")
    with pytest.raises(LayoutError, match="binary.json: not UTF-8 text"):
        load_layout(binary)


def test_an_electrode_given_twice_in_the_file_is_refused(tmp_path):
    text = json.dumps(default_data()).replace('"s1": [25]', '"s1": [25], "s1": [40]')
    with pytest.raises(LayoutError, match="layout.json: key 's1' is given twice"):
        load_layout(write(tmp_path, text))


def test_the_grid_of_a_user_layout_shows_where_it_stimulates_and_reads():
    data = default_data()
    data["electrodes"]["s0"], data["motor"]["up"] = [16], [20, 21]
    grid = layout_from_dict(data).grid().splitlines()
    assert grid[0].split() == [w for c in range(8) for w in ("col", str(c))]
    assert grid[8].split() == ["row", "0", "G", "D", "s0", ".", "p0", ".", "D", "G"]  # s0 on ch 16 = col 2, row 0
    assert grid[4].split()[2:] == ["R", ".", "U", "s4", "p4", ".", ".", "."]  # up: ch 20 = col 2, row 4


def test_a_layout_may_give_an_electrode_several_channels():
    electrodes = {e: (8 * 3 + i,) if i < 8 else (8 * 4 + i - 8,) for i, e in enumerate(ELECTRODES)}
    electrodes["s0"] = (24, 16)
    layout = ElectrodeLayout(electrodes, {"up": (12,), "down": (11,)})
    assert layout.channels_of("s0") == (24, 16)
    assert 16 in layout.stimulable_channels and len(layout.stimulable_channels) == 17


def test_the_grid_drawn_in_the_docs_is_the_default_layout():
    """docs/cl_bridge.md draws the 8 x 8 grid (row 7 at the top, column 0 on the left): check every cell."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "cl_bridge.md").read_text()
    rows = [line.split() for line in text.splitlines() if line.strip().startswith("row ")]
    assert [int(r[1]) for r in rows] == [7, 6, 5, 4, 3, 2, 1, 0]
    layout = load_layout()
    role = {ch: e for e, chans in layout.electrodes.items() for ch in chans}
    role.update({ch: "U" for ch in layout.motor["up"]})
    role.update({ch: "D" for ch in layout.motor["down"]})
    role.update({ch: "G" for ch in (0, 7, 56, 63)})
    role[4] = "R"
    for r in rows:
        row, cells = int(r[1]), r[2:]
        assert cells == [role.get(col * 8 + row, ".") for col in range(8)], f"row {row}"
    assert layout.grid() in text  # and the drawing the bridge prints is that one, to the character
