"""AEDAT 2.0 and 3.1 (``.aedat``): files built to the formats' specifications, read back exactly;
DAVIS AEDAT 2.0 against tonic's ``read_davis_346``, AEDAT 3.1 polarity packets against tonic's raw
reader; the packets, samples and chips the decoder skips or refuses; an AEDAT 4 file named ``.aedat``."""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pytest

from snn_cl.events import EventFileError, SensorSize, iter_events, read_events, read_recording


# ------------------------------------------------------------------------------- spec-built files
def aedat31(path, packets, source="DAVIS346B"):
    """An AEDAT 3.1 file; ``packets``: (type, events bytes, event size, capacity, number, ts overflow)."""
    header = b"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: " + source.encode() + b"\r\n"
    header += b"#Start-Time: 2017-01-01 12:00:00 (TZ+0000)\r\n#!END-HEADER\r\n"
    body = b""
    for kind, payload, size, capacity, number, overflow in packets:
        body += struct.pack("<hhiiiiii", kind, 1, size, 4, overflow, capacity, number, number) + payload
    path.write_bytes(header + body)
    return path


def polarity_packet(x, y, p, t, valid=None, overflow=0, spare=0):
    """A type-1 packet: uint32 (valid | p << 1 | y << 2 | x << 17) and int32 t per event, ``spare``
    unused slots after ``number`` events (capacity > number)."""
    valid = np.ones(len(x), bool) if valid is None else np.asarray(valid)
    data = np.zeros(len(x) + spare, dtype=[("data", "<u4"), ("t", "<i4")])
    data["data"][: len(x)] = valid | (np.asarray(p) << 1) | (np.asarray(y) << 2) | (np.asarray(x) << 17)
    data["t"][: len(x)] = t
    data["data"][len(x) :] = 0xFFFFFFFF  # garbage in the unused slots: never read
    return (1, data.tobytes(), 8, len(x) + spare, len(x), overflow)


def aedat2(path, address, t, chip="eu.seebetter.ini.chips.davis.Davis346B"):
    header = b"#!AER-DAT2.0\r\n# This is a raw AE data file - do not edit\r\n"
    if chip is not None:
        header += b"# AEChip: " + chip.encode() + b"\r\n"
    header += b"# AEDAT-2.0 written by a test\r\n"
    words = np.zeros(len(address), dtype=[("address", ">u4"), ("t", ">u4")])
    words["address"], words["t"] = address, t
    path.write_bytes(header + words.tobytes())
    return path


def davis_address(x, y, p, width=346, height=260):
    """jAER's DAVIS address of an event at (x, y) of the image (top-left origin)."""
    raw_x, raw_y = width - 1 - np.asarray(x), height - 1 - np.asarray(y)
    return (raw_y.astype(np.uint32) << 22) | (raw_x.astype(np.uint32) << 12) | (np.asarray(p, np.uint32) << 11)


def random_columns(n, width, height, seed=0, span=1_000_000):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span, n))
    return rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n), t


# ------------------------------------------------------------------------------------- AEDAT 3.1
def test_aedat31_polarity_packets_skipped_packets_invalid_events_and_overflow(tmp_path):
    x, y, p, t = random_columns(300, 346, 260)
    valid = np.ones(300, bool)
    valid[::7] = False
    packets = [
        polarity_packet(x[:100], y[:100], p[:100], t[:100], valid[:100], spare=5),
        (2, bytes(36 + 2 * 346 * 260), 36 + 2 * 346 * 260, 1, 1, 0),  # a frame
        (3, bytes(36 * 4), 36, 4, 4, 0),  # IMU6 samples
        polarity_packet(x[100:], y[100:], p[100:], t[100:], valid[100:], overflow=1),
    ]
    path = aedat31(tmp_path / "davis.aedat", packets)
    recording = read_recording(path)
    events = recording.events
    assert recording.sensor_size == SensorSize(346, 260) and not recording.metadata["sensor_size_inferred"]
    assert recording.metadata["format"] == "aedat3.1" and recording.metadata["source"] == "DAVIS346B"
    assert recording.metadata["aedat_skipped_packets"] == {"frame": 1, "imu6": 1}
    assert recording.metadata["aedat_invalid_events"] == int((~valid).sum())
    expected_t = np.concatenate([t[:100], t[100:] + (1 << 31)])[valid]
    np.testing.assert_array_equal(events["t"], expected_t)
    for name, column in (("x", x), ("y", y), ("p", p)):
        np.testing.assert_array_equal(events[name], column[valid])
    chunks = list(iter_events(path, chunk_events=64))
    assert len(chunks) > 2
    np.testing.assert_array_equal(np.concatenate(chunks), events)


def test_aedat31_agrees_with_tonics_raw_reader(tmp_path):
    tonic_io = pytest.importorskip("tonic.io")
    x, y, p, t = random_columns(500, 128, 128, seed=1)
    packets = [polarity_packet(x[:200], y[:200], p[:200], t[:200]), polarity_packet(x[200:], y[200:], p[200:], t[200:])]
    path = aedat31(tmp_path / "dvs.aedat", packets, source="DVS128")
    version, start, _ = tonic_io.read_aedat_header_from_file(str(path))
    raw = tonic_io.get_aer_events_from_file(str(path), version, start)
    ours = read_events(path)
    assert version == 3.1 and read_recording(path).sensor_size == SensorSize(128, 128)
    address = raw["address"]
    np.testing.assert_array_equal(ours["x"], (address >> 17) & 0x7FFF)
    np.testing.assert_array_equal(ours["y"], (address >> 2) & 0x7FFF)
    np.testing.assert_array_equal(ours["p"], (address >> 1) & 1)
    np.testing.assert_array_equal(ours["t"], raw["timeStamp"])


def test_aedat31_refusals(tmp_path):
    x, y, p, t = random_columns(50, 346, 260)
    whole = aedat31(tmp_path / "whole.aedat", [polarity_packet(x, y, p, t)]).read_bytes()
    (tmp_path / "cut.aedat").write_bytes(whole[:-10])
    with pytest.raises(EventFileError, match=r"cut\.aedat: AEDAT 3\.1 file ends inside a packet of 400 bytes"):
        read_events(tmp_path / "cut.aedat")
    (tmp_path / "open.aedat").write_bytes(b"#!AER-DAT3.1\r\n#Format: RAW\r\n")
    with pytest.raises(EventFileError, match=r"open\.aedat: AEDAT 3\.1 header has no '#!END-HEADER' line"):
        read_events(tmp_path / "open.aedat")
    odd = polarity_packet(x, y, p, t)
    aedat31(tmp_path / "odd.aedat", [(1, odd[1] + bytes(4 * 50), 12, 50, 50, 0)])
    with pytest.raises(EventFileError, match=r"odd\.aedat: AEDAT 3\.1 polarity packet at byte \d+ has 12-byte events"):
        read_events(tmp_path / "odd.aedat")
    (tmp_path / "v3.aedat").write_bytes(b"#!AER-DAT3.0\r\n")
    with pytest.raises(
        EventFileError, match=r"v3\.aedat: AEDAT 3\.0 is not supported \(AEDAT 2\.0, 3\.1 and 4\.0 are\)"
    ):
        read_events(tmp_path / "v3.aedat")
    (tmp_path / "text.aedat").write_text("t,x,y,p\n")
    with pytest.raises(EventFileError, match=r"text\.aedat: not an AEDAT file"):
        read_events(tmp_path / "text.aedat")


def test_aedat31_unknown_source_infers_or_takes_the_sensor_size(tmp_path):
    x, y, p, t = random_columns(50, 60, 40)
    path = aedat31(tmp_path / "custom.aedat", [polarity_packet(x, y, p, t)], source="MyCamera")
    assert read_recording(path).metadata["sensor_size_inferred"]
    assert read_recording(path, sensor_size=(60, 40)).sensor_size == SensorSize(60, 40)


# ------------------------------------------------------------------------------------- AEDAT 2.0
def test_aedat2_davis_skips_samples_and_agrees_with_tonic(tmp_path):
    x, y, p, t = random_columns(400, 346, 260, seed=2)
    address = davis_address(x, y, p)
    aps = (1 << 31) | (np.arange(20, dtype=np.uint32) << 12)  # APS ADC samples
    external = np.full(5, 1 << 10, np.uint32)  # external input events
    mixed_address = np.concatenate([address[:200], aps, external, address[200:]])
    mixed_t = np.concatenate([t[:200], np.full(25, t[199]), t[200:]])
    path = aedat2(tmp_path / "davis.aedat", mixed_address, mixed_t)
    recording = read_recording(path)
    assert recording.sensor_size == SensorSize(346, 260) and recording.metadata["aedat_skipped_samples"] == 25
    assert recording.metadata["chip"] == "eu.seebetter.ini.chips.davis.Davis346B"
    for name, column in (("t", t), ("x", x), ("y", y), ("p", p)):
        np.testing.assert_array_equal(recording.events[name], column)
    chunks = list(iter_events(path, chunk_events=50))
    np.testing.assert_array_equal(np.concatenate(chunks), recording.events)

    tonic_io = pytest.importorskip("tonic.io")
    dvs_only = aedat2(tmp_path / "dvs_only.aedat", address, t)
    _, _, theirs = tonic_io.read_davis_346(str(dvs_only))
    ours = read_events(dvs_only)
    for name in "txyp":
        np.testing.assert_array_equal(ours[name], theirs[name].astype(np.int64))


def test_aedat2_dvs128_layout_special_events_and_timestamp_wrap(tmp_path):
    # jAER's DVS128: x = 127 - bits 1-7, y (bottom origin) = bits 8-14, raw polarity 0 = ON
    x, y, p, t = random_columns(100, 128, 128, seed=3)
    raw = ((127 - y) << 8) | ((127 - x) << 1) | (1 - p)
    t = t.astype(np.int64)
    t += (1 << 32) - 1 - t[59]  # events 60.. are past the 32-bit wrap: the file holds t mod 2**32
    assert t[60] > 1 << 32
    address = np.concatenate([raw[:30], [0x8000], raw[30:]]).astype(np.uint32)
    stamps = np.concatenate([t[:30], [t[29]], t[30:]]) % (1 << 32)
    path = aedat2(tmp_path / "dvs128.aedat", address, stamps, chip="ch.unizh.ini.jaer.chip.retina.DVS128")
    recording = read_recording(path)
    assert recording.sensor_size == SensorSize(128, 128) and recording.metadata["aedat_skipped_samples"] == 1
    for name, column in (("t", t), ("x", x), ("y", y), ("p", p)):
        np.testing.assert_array_equal(recording.events[name], column)
    np.testing.assert_array_equal(np.concatenate(list(iter_events(path, chunk_events=16))), recording.events)


def test_aedat2_refusals(tmp_path):
    x, y, p, t = random_columns(10, 346, 260)
    with pytest.raises(
        EventFileError, match=r"cochlea\.aedat: AEDAT 2\.0 address layout of chip 'ch\.unizh\.ini\.caviar"
    ):
        read_events(
            aedat2(tmp_path / "cochlea.aedat", davis_address(x, y, p), t, chip="ch.unizh.ini.caviar.CochleaAERb")
        )
    with pytest.raises(EventFileError, match=r"nochip\.aedat: AEDAT 2\.0 header names no chip"):
        read_events(aedat2(tmp_path / "nochip.aedat", davis_address(x, y, p), t, chip=None))
    path = aedat2(tmp_path / "cut.aedat", davis_address(x, y, p), t)
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(EventFileError, match=r"cut\.aedat: AEDAT 2\.0 data ends with 5 stray bytes"):
        read_events(path)


# ----------------------------------------------------------------------------- AEDAT 4 as .aedat
def test_an_aedat4_file_named_aedat_is_read_as_aedat4(tmp_path, davis346_path):
    copy = tmp_path / "street.aedat"
    shutil.copyfile(davis346_path, copy)
    ours, reference = read_recording(copy), read_recording(davis346_path)
    assert ours.sensor_size == reference.sensor_size and ours.frames.shape == reference.frames.shape
    np.testing.assert_array_equal(ours.events, reference.events)
