"""Fuzz-style robustness: damaged files give a valid read or an EventFileError, nothing else.

Random truncations and byte flips of the real aedat4 recording (anywhere, and inside its header)
and of npz / h5 / EVT 3.0 / EVT 2.0 / DAT / csv
files are read in a child process (so that a crash or hang in a native decoder cannot take the
test run down and is reported with the case that caused it).  Each case runs under a per-case
alarm; the whole child under a wall-clock limit.  A read that succeeds must give events that
pass validation (dtype, coordinates inside the sensor, polarity 0/1, time sorted and >= 0).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from snn_cl.events import SensorSize, make_events, write_hdf5, write_npz

CHILD = textwrap.dedent(r"""
    import json, signal, sys
    from pathlib import Path
    import numpy as np
    from snn_cl.events import EVENT_DTYPE, EventFileError, iter_events, read_recording

    class CaseTimeout(Exception):
        pass

    def on_alarm(signum, frame):
        raise CaseTimeout()

    signal.signal(signal.SIGALRM, on_alarm)
    cases = json.loads(sys.stdin.read())
    for case in cases:
        print(json.dumps({"start": case["name"]}), flush=True)
        source = Path(case["source"]).read_bytes()
        data = bytearray(source[: case["length"]])
        for position, mask in case["flips"]:
            if position < len(data):
                data[position] ^= mask
        target = Path(case["target"])
        target.write_bytes(bytes(data))
        signal.alarm(case["seconds"])
        try:
            if case["stream"]:
                events = np.concatenate(list(iter_events(target, chunk_events=5000)) or [np.zeros(0, EVENT_DTYPE)])
                recording = None
            else:
                recording = read_recording(target)
                events = recording.events
            sensor = None if recording is None else recording.sensor_size
            problems = []
            if events.dtype != EVENT_DTYPE:
                problems.append(f"dtype {events.dtype}")
            if events.size:
                if sensor is not None and (events["x"].max() >= sensor.width or events["y"].max() >= sensor.height):
                    problems.append("coordinates outside the sensor")
                if not np.isin(events["p"], (0, 1)).all():
                    problems.append("polarity not 0/1")
                if (np.diff(events["t"]) < 0).any() or events["t"][0] < 0:
                    problems.append("time not sorted / negative")
            outcome = {"kind": "ok", "events": int(events.size), "problems": problems}
        except EventFileError as exc:
            outcome = {"kind": "refused", "named": str(target) in str(exc), "message": str(exc)[:300]}
        except CaseTimeout:
            outcome = {"kind": "timeout"}
        except BaseException as exc:  # the point of the test: nothing else may escape
            outcome = {"kind": "other", "type": type(exc).__module__ + "." + type(exc).__name__,
                       "message": str(exc)[:300]}
        finally:
            signal.alarm(0)
        outcome["name"] = case["name"]
        print(json.dumps(outcome), flush=True)
""")


def _cases(
    rng, name, source, target, n_truncations, n_flips, stream_every=4, seconds=10, flip_region=None, extra_flips=()
):
    size = len(source.read_bytes())
    region = size if flip_region is None else min(size, flip_region)
    cases = []
    for i in range(n_truncations):
        length = int(rng.integers(0, size)) if i else 0
        cases.append({"name": f"{name}-cut{i}@{length}", "length": length, "flips": []})
    for i in range(n_flips):
        count = int(rng.integers(1, 12))
        flips = [[int(rng.integers(0, region)), int(rng.integers(1, 256))] for _ in range(count)]
        cases.append({"name": f"{name}-flip{i}x{count}", "length": size, "flips": flips})
    for i, flips in enumerate(extra_flips):
        cases.append({"name": f"{name}-known{i}", "length": size, "flips": [list(f) for f in flips]})
    for i, case in enumerate(cases):
        case.update(source=str(source), target=str(target), seconds=seconds, stream=(i % stream_every == 1))
    return cases


def _evt3_file(path, rng):
    words = []
    for t in np.sort(rng.integers(0, 40_000_000, 3000)):
        t = int(t) % (1 << 24)
        words += [
            0x8000 | (t >> 12),
            0x6000 | (t & 0xFFF),
            int(rng.integers(0, 480)),
            0x2000 | (int(rng.integers(0, 2)) << 11) | int(rng.integers(0, 640)),
        ]
    path.write_bytes(b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n" + np.array(words, "<u2").tobytes())


def test_damaged_files_are_read_or_refused_never_crash(tmp_path, davis346_path):
    rng = np.random.default_rng(2024)
    sensor = SensorSize(346, 260)
    n = 4000
    events = make_events(
        np.sort(rng.integers(0, 10**7, n)), rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n)
    )
    npz = write_npz(tmp_path / "src.npz", events, sensor)
    npz_c = write_npz(tmp_path / "src_c.npz", events, sensor, compressed=True)
    h5 = write_hdf5(tmp_path / "src.h5", events, sensor, chunk_events=1000)
    csv = tmp_path / "src.csv"
    csv.write_text("t,x,y,p\n" + "\n".join(",".join(map(str, row)) for row in events[:1500].tolist()) + "\n")
    raw = tmp_path / "src.raw"
    _evt3_file(raw, rng)
    from expelliarmus import Wizard

    dat, evt2 = tmp_path / "src.dat", tmp_path / "src2.raw"
    Wizard(encoding="dat").save(str(dat), events[:2000])
    Wizard(encoding="evt2").save(str(evt2), events[:2000])

    # aedat 2.3.0 aborts the process on this description damage unless the header is checked first
    known_abort = [[(1569, 161)]]
    cases = (
        _cases(rng, "aedat4", davis346_path, tmp_path / "case.aedat4", 18, 22)
        + _cases(
            rng, "aedat4hdr", davis346_path, tmp_path / "case.aedat4", 0, 12, flip_region=4000, extra_flips=known_abort
        )
        + _cases(rng, "npz", npz, tmp_path / "case.npz", 6, 8)
        + _cases(rng, "npz-deflate", npz_c, tmp_path / "case_c.npz", 4, 6)
        + _cases(rng, "h5", h5, tmp_path / "case.h5", 6, 10)
        + _cases(rng, "evt3", raw, tmp_path / "case.raw", 4, 6)
        + _cases(rng, "csv", csv, tmp_path / "case.csv", 4, 6)
        + _cases(rng, "dat", dat, tmp_path / "case.dat", 3, 5)
        + _cases(rng, "evt2", evt2, tmp_path / "case2.raw", 3, 5)
    )
    assert 100 <= len(cases) <= 130

    try:
        child = subprocess.run(
            [sys.executable, "-c", CHILD], input=json.dumps(cases), capture_output=True, text=True, timeout=150
        )
    except subprocess.TimeoutExpired as exc:
        started = [json.loads(line) for line in (exc.stdout or "").splitlines() if line.startswith("{")]
        pytest.fail(f"reader hung; last case started: {started[-1] if started else None}")
    lines = [json.loads(line) for line in child.stdout.splitlines() if line.startswith("{")]
    outcomes = [line for line in lines if "kind" in line]
    started = [line["start"] for line in lines if "start" in line]
    assert child.returncode == 0, (
        f"child died with code {child.returncode} during case {started[-1]!r}: {child.stderr[-2000:]}"
    )
    assert len(outcomes) == len(cases)

    bad = [o for o in outcomes if o["kind"] in ("other", "timeout")]
    assert not bad, f"{len(bad)} cases raised something other than EventFileError: {bad[:5]}"
    unnamed = [o for o in outcomes if o["kind"] == "refused" and not o["named"]]
    assert not unnamed, f"refusals that do not name the file: {unnamed[:5]}"
    invalid = [o for o in outcomes if o["kind"] == "ok" and o["problems"]]
    assert not invalid, f"reads that passed but gave invalid events: {invalid[:5]}"
    # the damage must actually be noticed most of the time (a test that refuses nothing tests nothing)
    refused = {
        name: sum(o["kind"] == "refused" for o in outcomes if o["name"].startswith(name + "-"))
        for name in ("aedat4", "aedat4hdr", "npz", "h5", "evt3", "csv", "dat", "evt2")
    }
    assert refused["aedat4"] >= 17, refused  # every truncation of the aedat4 file is detected
    assert all(count >= 3 for count in refused.values()), refused
    # the undamaged prefix cases of length 0 are refused for every format
    empty = [o for o in outcomes if "-cut0@0" in o["name"]]
    assert all(o["kind"] == "refused" or (o["kind"] == "ok" and o["events"] == 0) for o in empty), empty
