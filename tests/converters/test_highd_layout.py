"""The highD file layout is spelled once (converters/highd_layout.py); every writer and reader agrees."""

from __future__ import annotations

import gzip

import pytest

from samllm.converters import highd_layout as layout
from samllm.converters.csv_table import read_typed_csv
from samllm.converters.highd import find_recordings
from samllm.simulate.highd_files import RECORDING_META_COLUMNS, TRACKS_COLUMNS, TRACKS_META_COLUMNS
from samllm.synthetic import write_synthetic_highd


def test_column_lists_are_highds_in_file_order():
    # The headers as highD's own files have them (see shared/reference/highd.md).
    assert layout.header(layout.TRACKS_COLUMNS) == (
        "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
        "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
        "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId"
    )
    assert layout.header(layout.TRACKS_META_COLUMNS) == (
        "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection,traveledDistance,"
        "minXVelocity,maxXVelocity,meanXVelocity,minDHW,minTHW,minTTC,numLaneChanges"
    )
    assert layout.header(layout.RECORDING_META_COLUMNS) == (
        "id,frameRate,locationId,speedLimit,month,weekDay,startTime,duration,totalDrivenDistance,"
        "totalDrivenTime,numVehicles,numCars,numTrucks,upperLaneMarkings,lowerLaneMarkings"
    )
    assert layout.TRACKS_REQUIRED == (
        "frame",
        "id",
        "x",
        "y",
        "width",
        "height",
        "xVelocity",
        "yVelocity",
        "xAcceleration",
        "yAcceleration",
    )
    assert len(layout.TRACKS_OPTIONAL) == 15 and "laneId" in layout.TRACKS_OPTIONAL
    assert set(layout.TRACKS_META_READ) <= set(layout.TRACKS_META_COLUMNS)
    assert list(layout.RECORDING_META_NUMERIC) == [
        "id",
        "frameRate",
        "locationId",
        "speedLimit",
        "duration",
        "numVehicles",
        "numCars",
        "numTrucks",
    ]


def test_the_simulators_writer_uses_the_same_lists():
    assert TRACKS_COLUMNS == tuple(layout.TRACKS_COLUMNS)
    assert TRACKS_META_COLUMNS == tuple(layout.TRACKS_META_COLUMNS)
    assert RECORDING_META_COLUMNS == tuple(layout.RECORDING_META_COLUMNS)


def test_file_names_and_patterns():
    assert layout.file_name("07", layout.TRACKS) == "07_tracks.csv"
    assert layout.file_name("07", layout.TRACKS_META, compressed=True) == "07_tracksMeta.csv.gz"
    assert layout.file_name("07", layout.RECORDING_META) == "07_recordingMeta.csv"
    assert layout.TRACKS_FILE_RE.match("12_tracks.csv.gz").group(1) == "12"
    assert layout.TRACKS_FILE_RE.match("12_tracksMeta.csv") is None
    for name in ("12", "12_tracks.csv", "12_recordingMeta.csv.gz", "12_tracksMeta"):
        assert layout.ANY_FILE_RE.match(name).group(1) == "12", name
    assert layout.ANY_FILE_RE.match("12_highway.png") is None
    assert layout.tracks_glob("03") == "03_tracks.csv*"


def test_file_path_prefers_the_plain_file_and_falls_back_to_gzip(tmp_path):
    prefix = tmp_path / "05"
    assert layout.file_path(prefix, layout.TRACKS) == tmp_path / "05_tracks.csv"  # neither: the plain name
    with gzip.open(tmp_path / "05_tracks.csv.gz", "wb") as fh:
        fh.write(b"x\n")
    assert layout.file_path(prefix, layout.TRACKS) == tmp_path / "05_tracks.csv.gz"
    (tmp_path / "05_tracks.csv").write_text("x\n")
    assert layout.file_path(prefix, layout.TRACKS) == tmp_path / "05_tracks.csv"


def test_synthetic_files_follow_the_layout_and_the_reader_finds_them(tmp_path):
    prefix = write_synthetic_highd(tmp_path, recording_id=3, num_vehicles=4, num_frames=200)
    files = find_recordings(prefix)[0]
    assert (files.tracks.name, files.tracks_meta.name, files.recording_meta.name) == (
        "03_tracks.csv",
        "03_tracksMeta.csv",
        "03_recordingMeta.csv",
    )
    for path, columns in (
        (files.tracks, layout.TRACKS_COLUMNS),
        (files.tracks_meta, layout.TRACKS_META_COLUMNS),
    ):
        assert path.read_text().splitlines()[0] == layout.header(columns)
    meta = read_typed_csv(files.tracks_meta, layout.TRACKS_META_READ)
    assert set(meta.column("class").to_pylist()) <= {layout.CAR, layout.TRUCK}
    rec_meta = files.recording_meta.read_text().splitlines()
    assert rec_meta[0] == layout.header(layout.RECORDING_META_COLUMNS)
    row = dict(zip(rec_meta[0].split(","), rec_meta[1].split(","), strict=True))
    assert float(row["speedLimit"]) == layout.NO_SPEED_LIMIT
    assert row["upperLaneMarkings"] == "8.51;12.26;16.01;19.76"


@pytest.mark.parametrize("kind", layout.KINDS)
def test_a_missing_file_is_named(tmp_path, kind):
    from samllm.converters.highd import read_recording
    from samllm.errors import SourceError

    prefix = write_synthetic_highd(tmp_path, recording_id=2, num_vehicles=3, num_frames=150)
    (tmp_path / layout.file_name("02", kind)).unlink()
    if kind == layout.TRACKS:  # without its tracks file a recording is not found at all
        with pytest.raises(SourceError, match="no highD recording"):
            find_recordings(tmp_path)
        return
    with pytest.raises(SourceError, match=f"02_{kind}.csv.*file not found"):
        read_recording(find_recordings(prefix)[0])
