"""Room labels per viewpoint: the region file format, its errors, and a procedural house's labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlnkit.errors import DataFormatError
from vlnkit.scenes.procedural.generator import GeneratorConfig, generate_house
from vlnkit.scenes.regions import Region, RegionAnnotations, house_regions, matterport_regions, write_regions


def test_house_regions_label_every_viewpoint_with_its_room() -> None:
    house = generate_house(5, GeneratorConfig(num_rooms=(3, 4)))
    regions = house_regions(house)
    kinds = {r.room_id: r.kind for r in house.rooms}
    assert set(regions) == {vp.viewpoint_id for vp in house.viewpoints}
    for vp in house.viewpoints:
        assert regions[vp.viewpoint_id] == Region(kinds[vp.room_id], vp.at_door is not None)
    assert any(r.doorway for r in regions.values()) and not all(r.doorway for r in regions.values())


def test_written_files_read_back(tmp_path: Path) -> None:
    house = generate_house(6, GeneratorConfig(num_rooms=(3, 4)))
    path = write_regions(tmp_path, house.scan, house_regions(house))
    assert path == tmp_path / f"{house.scan}.json"
    assert RegionAnnotations(tmp_path).for_scan(house.scan) == house_regions(house)


def test_bad_region_files_name_file_record_and_field(tmp_path: Path) -> None:
    (tmp_path / "s1.json").write_text(json.dumps({"vpA": {"room": "kitchen"}}))
    (tmp_path / "s2.json").write_text(json.dumps({"vpB": {"room": 3, "doorway": False}}))
    (tmp_path / "s3.json").write_text(json.dumps(["kitchen"]))
    regions = RegionAnnotations(tmp_path)
    with pytest.raises(DataFormatError, match=r"s1\.json: record vpA: field 'doorway'"):
        regions.for_scan("s1")
    with pytest.raises(DataFormatError, match=r"s2\.json: record vpB: field 'room'"):
        regions.for_scan("s2")
    with pytest.raises(DataFormatError, match=r"s3\.json: expected an object keyed by viewpoint"):
        regions.for_scan("s3")
    with pytest.raises(DataFormatError, match=r"missing\.json: file not found"):
        regions.for_scan("missing")
    with pytest.raises(DataFormatError, match="region folder not found"):
        RegionAnnotations(tmp_path / "nowhere")


HOUSE = """ASCII 1.1
H scanA house 10 3 0 0 0 0 0 3 1 1  0 0 0 0 0  0 0 0 5 5 3  0 0 0 0 0
L 0 3 floor  0 0 0  0 0 0 5 5 3  0 0 0 0 0
R 0 0 0 0 k  1 1 0  0 0 0 2 2 3  0 0 0 0 0
R 1 0 0 0 j  3 1 0  2 0 0 4 2 3  0 0 0 0 0
R 2 0 0 0 Z  3 3 0  2 2 0 4 4 3  0 0 0 0 0
P 0 0 1 door  2 0 0 2 1 2  0 0 0 0
P 0b22fa63d0f54a529c525afbf2e8bb25  0 0 0  1 1 1.5  0 0 0 0 0
P 5e0c7f0ad0ac4b0b9c8bd9d8b2c0e0f1  1 1 0  3 1 1.5  0 0 0 0 0
P 9a1c2f0ad0ac4b0b9c8bd9d8b2c0e0f2  2 2 0  3 3 1.5  0 0 0 0 0
"""


def test_matterport_house_files_give_plain_word_rooms(tmp_path: Path) -> None:
    path = tmp_path / "scanA.house"
    path.write_text(HOUSE)
    regions = matterport_regions(path)  # the portal line is skipped; junk region Z gives no label
    assert regions == {"0b22fa63d0f54a529c525afbf2e8bb25": Region("kitchen", False),
                       "5e0c7f0ad0ac4b0b9c8bd9d8b2c0e0f1": Region("laundry room", False)}
    write_regions(tmp_path / "regions", "scanA", regions)
    assert RegionAnnotations(tmp_path / "regions").for_scan("scanA") == regions
    path.write_text(HOUSE.replace("R 1 0 0 0 j", "R 7 0 0 0 j"))
    with pytest.raises(DataFormatError, match=r"scanA\.house: record line 9: field 'region_index'"):
        matterport_regions(path)
    path.write_text(HOUSE.replace("R 1 0 0 0 j  3 1 0  2 0 0 4 2 3  0 0 0 0 0", "R x"))
    with pytest.raises(DataFormatError, match=r"record line 5: malformed R line"):
        matterport_regions(path)


def test_regions_command_converts_house_files(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from vlnkit.cli.main import app

    (tmp_path / "scanA.house").write_text(HOUSE)
    result = CliRunner().invoke(app, ["regions", str(tmp_path / "scanA.house"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert "scanA: 2 viewpoints labelled" in result.output
    assert RegionAnnotations(tmp_path / "r").for_scan("scanA") == matterport_regions(tmp_path / "scanA.house")
