"""snn_cl.events.io: readers against independent readers, exact round trips, clear refusals."""

from __future__ import annotations

import os
import shutil

import h5py
import numpy as np
import pytest

from snn_cl.events import (
    EVENT_DTYPE,
    EventFileError,
    SensorSize,
    iter_events,
    make_events,
    read_events,
    read_recording,
    validate_events,
    write_events,
    write_hdf5,
    write_npz,
)

SENSOR = SensorSize(346, 260)


def random_events(n=5000, sensor=SENSOR, seed=0, t0=0, span=2_000_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + span, n))
    return make_events(t, rng.integers(0, sensor.width, n), rng.integers(0, sensor.height, n), rng.integers(0, 2, n))


def assert_same_events(a, b):
    assert a.dtype == EVENT_DTYPE and b.dtype == EVENT_DTYPE
    assert a.shape == b.shape
    for name in ("t", "x", "y", "p"):
        np.testing.assert_array_equal(a[name], b[name])


# ----------------------------------------------------------------------------- aedat4, real file
@pytest.fixture(scope="module")
def davis(davis346_path):
    return read_recording(davis346_path)


@pytest.fixture(scope="module")
def dv_reference(davis346_path):
    """Events and frames of the same file by an independent reader (iniVation's dv-processing)."""
    dv = pytest.importorskip("dv_processing")
    recording = dv.io.MonoCameraRecording(str(davis346_path))
    batches, frames = [], []
    while recording.isRunning():
        batch = recording.getNextEventBatch()
        if batch is not None:
            batches.append(batch.numpy())
    recording = dv.io.MonoCameraRecording(str(davis346_path))
    while True:
        frame = recording.getNextFrame()
        if frame is None:
            break
        frames.append(frame)
    return (np.concatenate(batches), recording.getEventResolution(), frames)


def test_aedat4_sensor_and_frames(davis):
    assert davis.sensor_size == SensorSize(346, 260)
    assert davis.metadata["sensor_size_inferred"] is False
    assert davis.frames.shape == (59, 260, 346) and davis.frames.dtype == np.uint8
    assert davis.frame_times.dtype == np.int64 and davis.frame_times.shape == (59,)
    assert (np.diff(davis.frame_times) > 0).all()
    # the data README: 78,830 events, 41,257 of them ON
    assert davis.events.size == 78_830 and int(davis.events["p"].sum()) == 41_257


def test_aedat4_matches_dv_processing(davis, dv_reference):
    ref, resolution, ref_frames = dv_reference
    events = davis.events
    assert (davis.sensor_size.width, davis.sensor_size.height) == tuple(resolution)
    assert events.size == ref.size
    assert int(events["t"].min()) == int(ref["timestamp"].min())
    assert int(events["t"].max()) == int(ref["timestamp"].max())
    for ours, theirs in (("x", "x"), ("y", "y")):
        assert int(events[ours].min()) == int(ref[theirs].min())
        assert int(events[ours].max()) == int(ref[theirs].max())
    assert int(events["p"].sum()) == int(ref["polarity"].sum())
    # and event by event
    np.testing.assert_array_equal(events["t"], ref["timestamp"])
    np.testing.assert_array_equal(events["x"], ref["x"])
    np.testing.assert_array_equal(events["y"], ref["y"])
    np.testing.assert_array_equal(events["p"], ref["polarity"])
    # frames: same count, timestamps and pixels
    assert len(ref_frames) == davis.frames.shape[0]
    # dv-processing stamps a frame at its exposure start; ours is the file's frame 't', the
    # exposure mid-point: check both against dv's start + exposure
    begin = np.array([f.timestamp for f in ref_frames], dtype=np.int64)
    exposure_us = np.array(
        [
            f.exposure // np.timedelta64(1, "us")
            if isinstance(f.exposure, np.timedelta64)
            else round(f.exposure.total_seconds() * 1e6)
            for f in ref_frames
        ],
        dtype=np.int64,
    )
    np.testing.assert_array_equal(davis.metadata["frame_exposure"][:, 0], begin)
    np.testing.assert_array_equal(davis.metadata["frame_exposure"][:, 1], begin + exposure_us)
    np.testing.assert_array_equal(davis.frame_times, begin + exposure_us // 2)
    np.testing.assert_array_equal(davis.frames, np.stack([f.image.reshape(260, 346) for f in ref_frames]))


@pytest.mark.parametrize("chunk_events", [1000, 30_000, 10**6])
def test_aedat4_iter_concatenation_equals_read(davis, davis346_path, chunk_events):
    chunks = list(iter_events(davis346_path, chunk_events=chunk_events))
    assert all(c.size == chunk_events for c in chunks[:-1]) and 0 < chunks[-1].size <= chunk_events
    assert_same_events(np.concatenate(chunks), davis.events)


def test_iter_time_windows_cover_stream_once(davis, davis346_path):
    chunk_us = 50_000
    chunks = list(iter_events(davis346_path, chunk_us=chunk_us))
    assert_same_events(np.concatenate(chunks), davis.events)
    t0 = int(davis.events["t"][0])
    windows = [((c["t"] - t0) // chunk_us) for c in chunks]
    # each chunk lies in one window, windows strictly increase
    assert all(w.min() == w.max() for w in windows)
    starts = [int(w[0]) for w in windows]
    assert starts == sorted(set(starts))
    assert starts[-1] == (int(davis.events["t"][-1]) - t0) // chunk_us


def test_iter_time_windows_skip_empty_windows(tmp_path):
    events = make_events([0, 10, 20, 5_000_000, 5_000_001, 9_999_999], [1] * 6, [2] * 6, [0, 1, 0, 1, 0, 1])
    path = write_npz(tmp_path / "gap.npz", events, SENSOR)
    chunks = list(iter_events(path, chunk_us=1_000_000, chunk_events=2))
    assert [c["t"].tolist() for c in chunks] == [[0, 10, 20], [5_000_000, 5_000_001], [9_999_999]]


# --------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize(
    "suffix,options",
    [
        (".npz", {}),
        (".npz", {"compressed": True}),
        (".h5", {}),
        (".hdf5", {"compression": None}),
        (".h5", {"compression": "lzf", "chunk_events": 777}),
    ],
)
def test_round_trip_exact(tmp_path, suffix, options):
    events = random_events(20_000, seed=3, t0=1_589_163_147_368_868)
    path = write_events(tmp_path / f"events{suffix}", events, SENSOR, **options)
    recording = read_recording(path)
    assert recording.sensor_size == SENSOR and recording.metadata["sensor_size_inferred"] is False
    assert_same_events(recording.events, events)
    # streaming gives the same, in chunks of the asked size
    chunks = list(iter_events(path, chunk_events=3000))
    assert [c.size for c in chunks] == [3000] * 6 + [2000]
    assert_same_events(np.concatenate(chunks), events)
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")], "temp file left behind"


def test_round_trip_real_recording_hdf5(tmp_path, davis):
    path = write_hdf5(tmp_path / "davis.h5", davis.events, davis.sensor_size)
    assert_same_events(read_events(path), davis.events)
    assert read_recording(path).sensor_size == SensorSize(346, 260)


def test_empty_round_trip(tmp_path):
    for name in ("empty.npz", "empty.h5"):
        path = write_events(tmp_path / name, np.zeros(0, EVENT_DTYPE), SENSOR)
        recording = read_recording(path)
        assert recording.events.size == 0 and recording.sensor_size == SENSOR
        assert list(iter_events(path)) == []


def test_write_refuses_invalid_events_and_keeps_old_file(tmp_path):
    path = write_npz(tmp_path / "keep.npz", random_events(10), SENSOR)
    before = path.read_bytes()
    bad = random_events(10)
    bad["x"][3] = 400
    with pytest.raises(EventFileError, match=r"keep\.npz: 1 events have x >= sensor width 346 \(max x 400"):
        write_npz(path, bad, SENSOR)
    assert path.read_bytes() == before
    with pytest.raises(EventFileError, match=r"out\.raw: cannot write '\.raw'"):
        write_events(tmp_path / "out.raw", random_events(10), SENSOR)
    with pytest.raises(EventFileError, match="without a sensor size"):
        write_npz(tmp_path / "x.npz", random_events(10), None)


# ------------------------------------------------------------------------------- hdf5 / numpy
def test_hdf5_layouts(tmp_path):
    events = random_events(1000, seed=5)
    root = tmp_path / "root.hdf5"
    with h5py.File(root, "w") as fh:  # columns at the root, polarity as bool, sensor_size attr
        for name in ("x", "y", "t"):
            fh[name] = events[name].astype(np.int32 if name != "t" else np.int64)
        fh["polarity"] = events["p"].astype(bool)
        fh.attrs["sensor_size"] = (346, 260)
    recording = read_recording(root)
    assert recording.sensor_size == SENSOR
    assert_same_events(recording.events, events)
    dsec = tmp_path / "dsec.h5"
    with h5py.File(dsec, "w") as fh:  # DSEC: events/{t,x,y,p}, uint32 t relative to t_offset
        group = fh.create_group("events")
        offset = int(events["t"][0])
        group["t"] = (events["t"] - offset).astype(np.uint32)
        for name in ("x", "y", "p"):
            group[name] = events[name]
        fh["t_offset"] = np.int64(offset)
    recording = read_recording(dsec)
    assert recording.metadata["sensor_size_inferred"] is True
    assert recording.sensor_size == SensorSize(int(events["x"].max()) + 1, int(events["y"].max()) + 1)
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(dsec, chunk_events=333))), events)


def test_npy_structured_and_nx4(tmp_path):
    events = random_events(4000, seed=6)
    structured = tmp_path / "ev.npy"
    np.save(structured, events)
    assert_same_events(read_events(structured), events)
    assert_same_events(np.concatenate(list(iter_events(structured, chunk_events=999))), events)
    table = tmp_path / "table.npy"
    np.save(table, np.stack([events[f].astype(np.float64) for f in ("t", "x", "y", "p")], axis=1))
    recording = read_recording(table, sensor_size=(346, 260))
    assert recording.sensor_size == SENSOR and recording.metadata["sensor_size_inferred"] is False
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(table, chunk_events=1500))), events)


def test_npz_structured_member_and_width_height(tmp_path):
    events = random_events(2500, seed=7)
    path = tmp_path / "structured.npz"
    np.savez_compressed(path, events=events, width=346, height=260)
    recording = read_recording(path)
    assert recording.sensor_size == SENSOR
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(path, chunk_events=1000))), events)


def test_sensor_size_override_is_checked_and_recorded(tmp_path):
    events = random_events(100)
    path = write_npz(tmp_path / "s.npz", events, SENSOR)
    recording = read_recording(path, sensor_size=SensorSize(640, 480))
    assert recording.sensor_size == SensorSize(640, 480)
    assert recording.metadata["sensor_size_in_file"] == SENSOR
    with pytest.raises(EventFileError, match=r"s\.npz: \d+ events have x >= sensor width 10"):
        read_recording(path, sensor_size=(10, 10))


# ------------------------------------------------------------------------------------ csv / txt
def test_text_event_camera_dataset_seconds(tmp_path):
    # the Event-Camera Dataset's events.txt: "t[s] x y p" with nanosecond digits, no header
    path = tmp_path / "events.txt"
    path.write_text(
        "0.000000000 33 39 1\n0.000011001 158 145 1\n0.000050500 88 143 0\n"
        "1.000000499 0 0 1\n1589163147.368868 345 259 0\n"
    )
    events = read_events(path)
    assert events["t"].tolist() == [0, 11, 51, 1_000_000, 1_589_163_147_368_868]  # half-up at the µs
    assert events["x"].tolist() == [33, 158, 88, 0, 345] and events["p"].tolist() == [1, 1, 0, 1, 0]
    recording = read_recording(path)
    assert recording.metadata["time_unit"] == "s" and recording.metadata["sensor_size_inferred"] is True
    assert recording.sensor_size == SensorSize(346, 260)


def test_text_csv_header_any_order_and_units(tmp_path):
    events = random_events(3000, seed=8)
    path = tmp_path / "events.csv"
    rows = "\n".join(f"{x},{y},{2 * p - 1},{t}" for t, x, y, p in events.tolist())
    path.write_text("# sensor_size 346 260\nx,y,polarity,timestamp\n" + rows + "\n")
    recording = read_recording(path)
    assert recording.sensor_size == SENSOR and recording.metadata["time_unit"] == "us"
    assert_same_events(recording.events, events)  # -1/+1 polarity mapped to 0/1
    assert_same_events(np.concatenate(list(iter_events(path, chunk_events=700))), events)
    ms = tmp_path / "ms.csv"
    ms.write_text("t_ms,x,y,p\n1.5,1,2,0\n2,3,4,1\n")
    assert read_events(ms)["t"].tolist() == [1500, 2000]


def test_text_whitespace_integer_microseconds_iter(tmp_path):
    events = random_events(2000, seed=9)
    path = tmp_path / "us.txt"
    path.write_text("% a comment\n" + "\n".join(" ".join(map(str, row)) for row in events.tolist()) + "\n")
    assert_same_events(read_events(path), events)
    assert_same_events(np.concatenate(list(iter_events(path, chunk_events=512))), events)


def test_text_with_a_byte_order_mark(tmp_path):
    # spreadsheet / pandas exports may start with a UTF-8 BOM: it is not part of the header or data
    events = random_events(20, seed=10)
    rows = "\n".join(",".join(map(str, row)) for row in events.tolist()) + "\n"
    for name, text in (("bom_header.csv", "t,x,y,p\n" + rows), ("bom_plain.csv", rows)):
        path = tmp_path / name
        path.write_bytes(b"\xef\xbb\xbf" + text.encode())
        assert_same_events(read_events(path), events)


# ------------------------------------------------------------------------------------ Prophesee
def evt2_words(events):
    """Spec EVT 2.0 (docs.prophesee.ai "EVT 2.0 Format"): 32-bit words, type in bits 31..28;
    EVT_TIME_HIGH (0x8) holds t >> 6, CD_OFF/CD_ON (0x0/0x1) hold t & 63 (bits 27..22), x (21..11),
    y (10..0)."""
    t = events["t"].astype(np.uint64)
    high = (np.uint64(0x8) << np.uint64(28)) | (t >> np.uint64(6))
    cd = (
        (events["p"].astype(np.uint64) << np.uint64(28))
        | ((t & np.uint64(63)) << np.uint64(22))
        | (events["x"].astype(np.uint64) << np.uint64(11))
        | events["y"].astype(np.uint64)
    )
    return np.stack([high, cd], axis=1).ravel().astype("<u4")


def evt3_words(events):
    """Spec EVT 3.0 (docs.prophesee.ai "EVT 3.0 Format"): 16-bit words, type in bits 15..12.
    EVT_TIME_HIGH 0x8 = t bits 23..12 (sent when it changes, wraps every 2**24 µs), EVT_TIME_LOW
    0x6 = t bits 11..0, EVT_ADDR_Y 0x0 = y, EVT_ADDR_X 0x2 = polarity (bit 11) + x, and vectors:
    VECT_BASE_X 0x3 = polarity + base x, VECT_12 0x4 / VECT_8 0x5 = bitmask of x = base + bit, base
    advancing by 12 / 8.  Runs of same (t, y, p) events with consecutive x are written as vectors."""
    words, last_high = [], None
    i, n = 0, events.size
    while i < n:
        t, y, p = int(events["t"][i]), int(events["y"][i]), int(events["p"][i])
        high = (t >> 12) & 0xFFF
        if high != last_high:
            words.append(0x8000 | high)
            last_high = high
        words.append(0x6000 | (t & 0xFFF))
        words.append(0x0000 | y)
        j = i
        while (
            j + 1 < n
            and events["t"][j + 1] == t
            and events["y"][j + 1] == y
            and events["p"][j + 1] == p
            and events["x"][j + 1] == events["x"][j] + 1
        ):
            j += 1
        if j - i + 1 >= 12:  # a run: VECT_BASE_X then VECT_12 / VECT_8 masks (all bits set)
            x, left = int(events["x"][i]), j - i + 1
            words.append(0x3000 | (p << 11) | x)
            while left >= 12:
                words.append(0x4000 | 0xFFF)
                left -= 12
            if left >= 8:
                words.append(0x5000 | 0xFF)
                left -= 8
            i = j + 1 - left  # the rest as single events
        while i <= j:
            words.append(0x2000 | (p << 11) | int(events["x"][i]))
            i += 1
    return np.array(words, dtype="<u2")


def evt3_words_fast(events):
    """Spec EVT 3.0 like :func:`evt3_words`, vectorised, single events only (no vectors)."""
    t = events["t"].astype(np.int64)
    high = (t >> 12) & 0xFFF
    new_high = np.concatenate(([True], high[1:] != high[:-1]))
    words = np.stack(
        [
            0x8000 | high,
            0x6000 | (t & 0xFFF),
            events["y"].astype(np.int64),
            0x2000 | (events["p"].astype(np.int64) << 11) | events["x"],
        ],
        axis=1,
    )
    keep = np.ones(words.shape, dtype=bool)
    keep[:, 0] = new_high
    return words[keep].astype("<u2")


def prophesee_events(n, seed, width=640, height=480, span=60_000_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span, n))
    return make_events(t, rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n))


def test_evt3_spec_file_with_time_wraps_and_vectors(tmp_path):
    # 60 s crosses the 24-bit (16.8 s) EVT_TIME_HIGH wrap three times
    events = prophesee_events(3000, seed=11)
    run = make_events(np.full(30, 20_000_000), np.arange(100, 130), np.full(30, 7), np.ones(30))
    events = np.concatenate([events, run])
    events = events[np.argsort(events["t"], kind="stable")]
    path = tmp_path / "spec.raw"
    header = b"% camera_integrator_name Prophesee\n% evt 3.0\n% format EVT3;height=480;width=640\n% end\n"
    path.write_bytes(header + evt3_words(events).tobytes())
    recording = read_recording(path)
    assert recording.sensor_size == SensorSize(640, 480) and recording.metadata["format"] == "evt3"
    assert recording.metadata["evt3_dropped_undefined"] == 0
    assert_same_events(recording.events, events)
    for chunk_events in (100, 4096, 10**6):
        assert_same_events(np.concatenate(list(iter_events(path, chunk_events=chunk_events))), events)


def test_evt3_decoder_agrees_with_expelliarmus_where_expelliarmus_is_right(tmp_path):
    """expelliarmus decodes x, y, p and vectors correctly; its time is right while EVT_TIME_LOW never
    decreases (all events inside one 4096 µs period).  Compare there, and show the drift after."""
    from expelliarmus import Wizard

    events = prophesee_events(2000, seed=12, span=4096)
    run = make_events(np.full(20, 2000), np.arange(300, 320), np.full(20, 9), np.zeros(20))
    events = np.concatenate([events, run])
    events = events[np.argsort(events["t"], kind="stable")]
    path = tmp_path / "one_period.raw"
    path.write_bytes(b"% evt 3.0\n% end\n" + evt3_words(events).tobytes())
    theirs = Wizard(encoding="evt3", fpath=str(path)).read()
    ours = read_events(path)
    for name in ("t", "x", "y", "p"):
        np.testing.assert_array_equal(ours[name], theirs[name])
    # across periods expelliarmus adds 4096 µs per EVT_TIME_LOW decrease (issue #19); we do not
    two = make_events([4000, 4106], [1, 2], [3, 3], [1, 1])
    path2 = tmp_path / "two_periods.raw"
    path2.write_bytes(b"% evt 3.0\n% end\n" + evt3_words(two).tobytes())
    assert read_events(path2)["t"].tolist() == [4000, 4106]
    assert Wizard(encoding="evt3", fpath=str(path2)).read()["t"].tolist() == [4000, 4106 + 4096]


def test_evt2_spec_file_and_expelliarmus_writer(tmp_path):
    events = prophesee_events(5000, seed=13, span=2**33)  # t beyond 32 bits
    path = tmp_path / "spec2.raw"
    path.write_bytes(b"% evt 2.0\n% geometry 640x480\n% end\n" + evt2_words(events).tobytes())
    recording = read_recording(path)
    assert recording.sensor_size == SensorSize(640, 480) and recording.metadata["format"] == "evt2"
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(path, chunk_events=1234))), events)
    # a file from the maintained library's own writer (its EVT 2.0 writer handles t < 2**32)
    from expelliarmus import Wizard

    small = prophesee_events(3000, seed=14)
    written = tmp_path / "wizard2.raw"
    Wizard(encoding="evt2").save(str(written), small)
    recording = read_recording(written)
    assert recording.metadata["sensor_size_inferred"] is True
    assert_same_events(recording.events, small)


def test_dat_from_expelliarmus_writer_with_geometry(tmp_path):
    from expelliarmus import Wizard

    events = prophesee_events(4000, seed=15, width=304, height=240)
    plain = tmp_path / "plain.dat"
    Wizard(encoding="dat").save(str(plain), events)
    assert_same_events(read_events(plain), events)
    # DAT headers of Prophesee's tools carry "% Width" / "% Height" lines
    data = plain.read_bytes()
    body = data[data.index(b"% Version 2 \n") + len(b"% Version 2 \n") :]
    with_size = tmp_path / "sized.dat"
    with_size.write_bytes(b"% Date 2020-01-01 00:00:00\n% Version 2\n% Height 240\n% Width 304\n" + body)
    recording = read_recording(with_size)
    assert recording.sensor_size == SensorSize(304, 240)
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(with_size, chunk_events=1000))), events)


# ------------------------------------------------------------------------------- refusals
def _message(excinfo):
    return str(excinfo.value)


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(EventFileError) as excinfo:
        read_events(tmp_path / "nothing.aedat4")
    assert _message(excinfo) == f"{tmp_path / 'nothing.aedat4'}: file does not exist"
    odd = tmp_path / "events.xyz"
    odd.write_text("1 2 3 1\n")
    with pytest.raises(EventFileError, match=r"events\.xyz: unknown event file extension '\.xyz'; known: .*\.aedat4"):
        read_events(odd)
    (tmp_path / "dir.h5").mkdir()
    with pytest.raises(EventFileError, match=r"dir\.h5: is not a regular file"):
        read_events(tmp_path / "dir.h5")
    assert isinstance(EventFileError(None, "x"), ValueError)


def test_unreadable_file(tmp_path, monkeypatch):
    path = write_npz(tmp_path / "locked.npz", random_events(5), SENSOR)
    path.chmod(0)
    if os.geteuid() == 0:  # root reads any file (CI, docker): make the permission check see a denial
        import snn_cl.events.io as events_io

        real_access = os.access
        monkeypatch.setattr(
            events_io.os,
            "access",
            lambda p, mode, **kw: False if os.fspath(p) == os.fspath(path) else real_access(p, mode, **kw),
        )
    try:
        with pytest.raises(EventFileError, match=r"locked\.npz: file is not readable"):
            read_events(path)
    finally:
        path.chmod(0o600)


def test_truncated_files(tmp_path, davis346_path):
    aedat = tmp_path / "cut.aedat4"
    aedat.write_bytes(davis346_path.read_bytes()[:100_000])
    with pytest.raises(EventFileError, match=r"cut\.aedat4: aedat4 decoder failed .*truncated or corrupt"):
        read_recording(aedat)
    with pytest.raises(EventFileError, match=r"cut\.aedat4: aedat4 decoder failed"):
        list(iter_events(aedat))
    npz = write_npz(tmp_path / "whole.npz", random_events(1000), SENSOR)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(npz.read_bytes()[:5000])
    with pytest.raises(EventFileError, match=r"cut\.npz: cannot read as npz"):
        read_events(cut)
    h5 = write_hdf5(tmp_path / "whole.h5", random_events(1000), SENSOR)
    cut_h5 = tmp_path / "cut.h5"
    cut_h5.write_bytes(h5.read_bytes()[:3000])
    with pytest.raises(EventFileError, match=r"cut\.h5: cannot read as hdf5"):
        read_events(cut_h5)
    raw = tmp_path / "cut.raw"
    raw.write_bytes(b"% evt 3.0\n% end\n" + evt3_words(prophesee_events(50, 1)).tobytes() + b"\x01")
    with pytest.raises(EventFileError, match=r"cut\.raw: EVT3 data ends with 1 stray bytes .* truncated file"):
        read_events(raw)
    npy = tmp_path / "cut.npy"
    np.save(npy, random_events(1000))
    npy.write_bytes(npy.read_bytes()[:4000])
    with pytest.raises(EventFileError, match=r"cut\.npy: cannot read as npy"):
        read_events(npy)


def test_corrupt_headers_and_contents(tmp_path):
    raw = tmp_path / "noenc.raw"
    raw.write_bytes(b"% date 2020\n% end\n" + b"\x00" * 16)
    with pytest.raises(EventFileError, match=r"noenc\.raw: RAW header names no encoding"):
        read_events(raw)
    bad3 = tmp_path / "bad3.raw"
    bad3.write_bytes(b"% evt 3.0\n% end\n" + np.array([0x8000, 0x6001, 0x0005, 0x9000], "<u2").tobytes())
    with pytest.raises(EventFileError, match=r"bad3\.raw: 1 EVT 3.0 words have unknown type \(first 0x9"):
        read_events(bad3)
    bad2 = tmp_path / "bad2.raw"
    bad2.write_bytes(b"% evt 2.0\n% end\n" + np.array([0x80000000, 0x10000000, 0x30000000], "<u4").tobytes())
    with pytest.raises(EventFileError, match=r"bad2\.raw: 1 EVT 2.0 words .* unknown type \(first 0x3"):
        read_events(bad2)
    not_aedat = tmp_path / "text.aedat4"
    not_aedat.write_text("hello")
    with pytest.raises(EventFileError, match=r"text\.aedat4: not an AEDAT 4 file \(no '#!AER-DAT4.0' magic\)"):
        read_events(not_aedat)
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(os.urandom(2048))
    with pytest.raises(EventFileError, match=r"garbage\.h5: cannot read as hdf5"):
        read_events(garbage)
    nodata = tmp_path / "nodata.h5"
    with h5py.File(nodata, "w") as fh:
        fh["x"] = np.arange(3)
    with pytest.raises(EventFileError, match=r"nodata\.h5: HDF5 file has no event datasets"):
        read_events(nodata)
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(EventFileError, match=r"binary\.csv: not a text file"):
        read_events(binary)
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("1,2,3,1\n2,3,4\n")
    with pytest.raises(EventFileError, match=r"ragged\.csv: malformed text line"):
        read_events(ragged)
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.zeros((5, 3)))
    with pytest.raises(EventFileError, match=r"wrong\.npy: array of dtype float64 and shape \(5, 3\) is not events"):
        read_events(wrong)


def _write_columns(path, **columns):
    np.savez(path, **columns)
    return path


def test_coordinates_outside_sensor(tmp_path):
    events = random_events(100)
    x = events["x"].astype(np.int64)
    x[[5, 9, 11]] = [346, 400, 350]
    path = _write_columns(
        tmp_path / "foo.npz", t=events["t"], x=x, y=events["y"], p=events["p"], sensor_size=[346, 260]
    )
    with pytest.raises(EventFileError) as excinfo:
        read_events(path)
    assert _message(excinfo) == f"{path}: 3 events have x >= sensor width 346 (max x 400, first at event 5)"
    y = events["y"].astype(np.int64)
    y[0] = -1
    path = _write_columns(tmp_path / "neg.npz", t=events["t"], x=events["x"], y=y, p=events["p"])
    with pytest.raises(EventFileError, match=r"neg\.npz: 1 events have negative y \(first at event 0: -1\)"):
        read_events(path)
    path = _write_columns(tmp_path / "big.npz", t=events["t"], x=np.full(100, 70_000), y=events["y"], p=events["p"])
    with pytest.raises(EventFileError, match=r"big\.npz: 100 events have x >= the uint16 limit 65536"):
        read_events(path)


def test_polarity_values(tmp_path):
    events = random_events(50)
    for values, expected in (([-1, 1], [0, 1]), ([False, True], [0, 1])):
        p = np.resize(np.array(values), 50)
        path = _write_columns(tmp_path / "pm.npz", t=events["t"], x=events["x"], y=events["y"], p=p)
        assert read_events(path)["p"].tolist() == np.resize(np.array(expected), 50).tolist()
    p = events["p"].astype(np.int64)
    p[[3, 4]] = [2, 7]
    path = _write_columns(tmp_path / "pol.npz", t=events["t"], x=events["x"], y=events["y"], p=p)
    with pytest.raises(
        EventFileError,
        match=r"pol\.npz: 2 events have polarity outside 0/1 \(values found: 0, 1, 2, 7; "
        r"first at event 3\)",
    ):
        read_events(path)
    mixed = np.resize(np.array([-1, 0, 1]), 50)
    path = _write_columns(tmp_path / "mixed.npz", t=events["t"], x=events["x"], y=events["y"], p=mixed)
    with pytest.raises(EventFileError, match=r"mixed\.npz: \d+ events have polarity outside 0/1"):
        read_events(path)


def test_polarity_convention_is_kept_across_stream_chunks(tmp_path):
    # a -1/+1 file streamed in chunks: a chunk of only OFF (-1) events maps like a whole read
    events = random_events(12)
    pm = np.array([-1] * 5 + [1] * 7)
    path = _write_columns(tmp_path / "pm.npz", t=events["t"], x=events["x"], y=events["y"], p=pm)
    expected = [0] * 5 + [1] * 7
    assert read_events(path)["p"].tolist() == expected
    for chunk_events in (1, 3, 5):
        assert np.concatenate(list(iter_events(path, chunk_events=chunk_events)))["p"].tolist() == expected
    # a file whose first half is 0/1 and second half -1/+1 is refused whole, and so in chunks
    mixed = np.array([0, 1] * 3 + [-1, 1] * 3)
    path = _write_columns(tmp_path / "switch.npz", t=events["t"], x=events["x"], y=events["y"], p=mixed)
    with pytest.raises(EventFileError, match=r"switch\.npz: \d+ events have polarity outside 0/1"):
        read_events(path)
    with pytest.raises(
        EventFileError,
        match=r"switch\.npz: polarity convention changes inside the file: events "
        r"before event 6 use 0/1, later ones -1/\+1 \(first at event 6\)",
    ):
        list(iter_events(path, chunk_events=6))


def test_timestamps_backwards_refused_or_stably_sorted(tmp_path):
    t = np.array([10, 20, 15, 30, 30, 25], dtype=np.int64)
    x = np.arange(6)
    path = _write_columns(tmp_path / "back.npz", t=t, x=x, y=x, p=np.ones(6, np.int8))
    with pytest.raises(EventFileError) as excinfo:
        read_events(path)
    assert _message(excinfo) == (
        f"{path}: timestamps go backwards at 2 places (first at event 2: t=15 after 20); "
        f"pass sort=True to sort them (stable)"
    )
    events = read_events(path, sort=True)
    assert events["t"].tolist() == [10, 15, 20, 25, 30, 30]
    assert events["x"].tolist() == [0, 2, 1, 5, 3, 4]  # stable: the two t=30 keep their order
    # across a chunk border: each chunk is sorted, the stream is not
    t2 = np.array([1, 2, 3, 4, 0, 5], dtype=np.int64)
    path = _write_columns(tmp_path / "border.npz", t=t2, x=x, y=x, p=np.ones(6, np.int8))
    with pytest.raises(
        EventFileError,
        match=r"border\.npz: timestamps go backwards across a chunk border "
        r"\(event 4: t=0 after 4\)",
    ):
        list(iter_events(path, chunk_events=4))
    with pytest.raises(EventFileError, match=r"border\.npz: timestamps go backwards across a chunk border"):
        list(iter_events(path, chunk_events=4, sort=True))


def test_negative_and_nonfinite_timestamps(tmp_path):
    x = np.arange(4)
    path = _write_columns(tmp_path / "negt.npz", t=np.array([-5, 1, 2, 3]), x=x, y=x, p=np.ones(4, np.int8))
    with pytest.raises(EventFileError, match=r"negt\.npz: 1 events have negative t \(first at event 0: -5 µs\)"):
        read_events(path)
    path = _write_columns(tmp_path / "nan.npz", t=np.array([0.0, np.nan, 2.0, np.inf]), x=x, y=x, p=np.ones(4))
    with pytest.raises(EventFileError, match=r"nan\.npz: 2 events have NaN or infinite t \(first at event 1\)"):
        read_events(path)
    path = _write_columns(tmp_path / "frac.npz", t=np.array([0.0, 1.5, 2.0, 3.0]), x=x, y=x, p=np.ones(4))
    with pytest.raises(EventFileError, match=r"frac\.npz: 1 events have a non-integer t \(t is read as integer"):
        read_events(path)
    text = tmp_path / "nan.txt"
    text.write_text("0.1 1 2 1\nnan 1 2 1\n")
    with pytest.raises(EventFileError, match=r"nan\.txt: 1 events have NaN or infinite t"):
        read_events(text)
    text = tmp_path / "nanx.csv"
    text.write_text("t,x,y,p\n1,1,2,1\n2,nan,2,1\n")
    with pytest.raises(EventFileError, match=r"nanx\.csv: 1 events have NaN or infinite x"):
        read_events(text)
    text = tmp_path / "negt.txt"
    text.write_text("0.1 1 2 1\n-0.5 1 2 1\n")
    with pytest.raises(EventFileError, match=r"negt\.txt: 1 events have negative t"):
        read_events(text)
    text = tmp_path / "mixed_units.txt"
    text.write_text("\n".join(f"{i} 1 2 1" for i in range(1500)) + "\n1500.5 1 2 1\n")
    with pytest.raises(EventFileError, match=r"mixed_units\.txt: t has a fraction of a µs .* name the unit"):
        read_events(text)


def test_validate_events_in_memory():
    events = random_events(10)
    out = validate_events(events, SENSOR)
    assert out is not events and out.dtype == EVENT_DTYPE
    assert_same_events(out, events)
    bad = events.copy()
    bad["y"][2] = 260
    with pytest.raises(EventFileError, match=r"^<memory>: 1 events have y >= sensor height 260 \(max y 260"):
        validate_events(bad, (346, 260))
    with pytest.raises(EventFileError, match=r"lack the fields \['p'\]"):
        validate_events({"t": [1], "x": [1], "y": [1]})
    with pytest.raises(ValueError, match="chunk_events must be a positive integer"):
        iter_events(__file__, chunk_events=0)


def test_uppercase_extension_and_spaces_in_path(davis346_path, tmp_path):
    copy = tmp_path / "copy of street.AEDAT4"
    shutil.copy(davis346_path, copy)
    assert_same_events(read_events(copy), read_events(davis346_path))


def test_evt3_decoder_state_carries_across_any_block_border():
    """Splitting the word stream anywhere (inside vector runs, between TIME_HIGH and TIME_LOW,
    across a 24-bit wrap) gives the same events as decoding it whole."""
    from snn_cl.events.readers.prophesee import Evt3Decoder

    events = prophesee_events(60, seed=21, span=40_000_000)
    runs = [
        make_events(np.full(23, t), np.arange(50, 73), np.full(23, 4), np.full(23, p))
        for t, p in ((16_777_000, 1), (16_777_300, 0), (30_000_000, 1))
    ]
    events = np.concatenate([events, *runs])
    events = events[np.argsort(events["t"], kind="stable")]
    words = evt3_words(events)
    whole = Evt3Decoder().decode(words)
    assert whole["t"].tolist() == events["t"].tolist() and whole["x"].tolist() == events["x"].tolist()
    for block in (1, 2, 3, 5, 7, 13, 64):
        decoder = Evt3Decoder()
        parts = [decoder.decode(words[i : i + block]) for i in range(0, words.size, block)]
        for name in ("t", "x", "y", "p"):
            np.testing.assert_array_equal(np.concatenate([part[name] for part in parts]), events[name])
        assert decoder.dropped == 0


def test_writers_refuse_unsorted_events_with_a_hint(tmp_path):
    events = random_events(20)[::-1]
    with pytest.raises(EventFileError, match=r"u\.h5: timestamps go backwards .* sort them before writing"):
        write_hdf5(tmp_path / "u.h5", events, SENSOR)
    assert not (tmp_path / "u.h5").exists()


def test_streaming_memory_is_bounded_by_the_chunk(tmp_path):
    """iter_events must not load the file: the peak of numpy/h5py/zip allocations while streaming
    a 1.5 M-event file (22 MB as events) in 20 k-event chunks stays far below the file's size."""
    import tracemalloc

    n = 1_500_000
    events = prophesee_events(n, seed=31, span=600_000_000)
    whole_bytes = events.nbytes
    paths = [
        write_npz(tmp_path / "m.npz", events, SensorSize(640, 480)),
        write_npz(tmp_path / "mc.npz", events, SensorSize(640, 480), compressed=True),
        write_hdf5(tmp_path / "m.h5", events, SensorSize(640, 480), compression="lzf", chunk_events=20_000),
    ]
    np.save(tmp_path / "m.npy", events)
    paths.append(tmp_path / "m.npy")
    raw = tmp_path / "m.raw"
    raw.write_bytes(b"% evt 2.0\n% geometry 640x480\n% end\n" + evt2_words(events).tobytes())
    paths.append(raw)
    raw3 = tmp_path / "m3.raw"
    raw3.write_bytes(b"% evt 3.0\n% geometry 640x480\n% end\n" + evt3_words_fast(events).tobytes())
    paths.append(raw3)
    for path in paths:
        tracemalloc.start()
        try:
            count = sum(chunk.size for chunk in iter_events(path, chunk_events=20_000))
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert count == n
        assert peak < whole_bytes / 5, f"{path.name}: peak {peak / 1e6:.1f} MB for a {whole_bytes / 1e6:.1f} MB stream"


def test_hdf5_compound_and_npz_table_layouts(tmp_path):
    events = random_events(1200, seed=41)
    compound = tmp_path / "compound.h5"
    with h5py.File(compound, "w") as fh:
        fh["events"] = events
        fh["events"].attrs["width"], fh["events"].attrs["height"] = 346, 260
        fh.attrs["width"], fh.attrs["height"] = 346, 260
    recording = read_recording(compound)
    assert recording.sensor_size == SENSOR
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(compound, chunk_events=500))), events)
    table = tmp_path / "table.npz"
    np.savez(
        table,
        events=np.stack([events[f].astype(np.int64) for f in ("t", "x", "y", "p")], axis=1),
        sensor_size=np.array([346, 260]),
    )
    recording = read_recording(table)
    assert recording.sensor_size == SENSOR
    assert_same_events(recording.events, events)
    assert_same_events(np.concatenate(list(iter_events(table, chunk_events=500))), events)
