"""Throughput of snn_cl.events.io readers: events/s and real-time factor, whole-file and streamed.

Run:  SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_events_io.py [--events 2000000]

Synthetic files hold ``--events`` events over 60 s on a 640 x 480 sensor (~33 k events/s x 1000,
a busy scene); the real DAVIS346 recording is read as it is.  Real-time factor = recorded
seconds / wall seconds.  Numbers on a shared 2-core machine are noisy: take the best of
``--repeat`` runs and compare ratios, not absolute values.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from snn_cl.events import SensorSize, iter_events, make_events, read_events, write_hdf5, write_npz  # noqa: E402


def evt3_bytes(events) -> bytes:
    # spec EVT 3.0, one TIME_HIGH per change + TIME_LOW + ADDR_Y + ADDR_X per event (no vectors: worst case)
    t = events["t"]
    high = (t >> 12) & 0xFFF
    new_high = np.concatenate(([True], high[1:] != high[:-1]))
    per_event = np.stack(
        [
            0x8000 | high,
            0x6000 | (t & 0xFFF),
            events["y"].astype(np.int64),
            0x2000 | (events["p"].astype(np.int64) << 11) | events["x"],
        ],
        axis=1,
    )
    keep = np.ones(per_event.shape, dtype=bool)
    keep[:, 0] = new_high
    return per_event[keep].astype("<u2").tobytes()


def evt2_bytes(events) -> bytes:
    t = events["t"].astype(np.uint64)
    high = (np.uint64(8) << np.uint64(28)) | (t >> np.uint64(6))
    cd = (
        (events["p"].astype(np.uint64) << np.uint64(28))
        | ((t & np.uint64(63)) << np.uint64(22))
        | (events["x"].astype(np.uint64) << np.uint64(11))
        | events["y"].astype(np.uint64)
    )
    return np.stack([high, cd], axis=1).ravel().astype("<u4").tobytes()


def best_of(repeat, call):
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        result = call()
        best = min(best, time.perf_counter() - start)
    return best, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=2_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n, sensor, span_us = args.events, SensorSize(640, 480), 60_000_000
    rng = np.random.default_rng(0)
    events = make_events(
        np.sort(rng.integers(0, span_us, n)), rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n)
    )
    folder = Path(tempfile.mkdtemp(prefix="bench_events_io_"))
    files = {}
    files["npz"] = write_npz(folder / "e.npz", events, sensor)
    files["npz (deflate)"] = write_npz(folder / "c.npz", events, sensor, compressed=True)
    files["hdf5 (gzip)"] = write_hdf5(folder / "g.h5", events, sensor)
    files["hdf5 (none)"] = write_hdf5(folder / "n.h5", events, sensor, compression=None)
    np.save(folder / "e.npy", events)
    files["npy"] = folder / "e.npy"
    (folder / "e3.raw").write_bytes(b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n" + evt3_bytes(events))
    files["raw EVT3 (numpy decoder)"] = folder / "e3.raw"
    (folder / "e2.raw").write_bytes(b"% evt 2.0\n% geometry 640x480\n% end\n" + evt2_bytes(events))
    files["raw EVT2 (expelliarmus)"] = folder / "e2.raw"
    text_n = min(n, 200_000)
    with open(folder / "e.csv", "w") as fh:
        fh.write("t,x,y,p\n")
        np.savetxt(fh, np.stack([events[f][:text_n].astype(np.int64) for f in "txyp"], axis=1), fmt="%d", delimiter=",")
    files["csv (first 200k)"] = folder / "e.csv"
    assets = os.environ.get("SNN_CL_ASSETS")
    if assets and (Path(assets) / "davis346_street.aedat4").is_file():
        files["aedat4 DAVIS346 (real)"] = Path(assets) / "davis346_street.aedat4"

    print(f"{'format':28s} {'events':>9s} {'read Mev/s':>11s} {'RT factor':>10s} {'iter Mev/s':>11s} {'MB':>7s}")
    for name, path in files.items():
        wall, got = best_of(args.repeat, lambda: read_events(path))
        iwall, _ = best_of(args.repeat, lambda: sum(c.size for c in iter_events(path, chunk_events=250_000)))
        recorded_s = (int(got["t"][-1]) - int(got["t"][0])) / 1e6 if got.size else 0.0
        print(
            f"{name:28s} {got.size:9d} {got.size / wall / 1e6:11.2f} {recorded_s / wall:10.1f} "
            f"{got.size / iwall / 1e6:11.2f} {path.stat().st_size / 1e6:7.1f}"
        )
    for path in folder.iterdir():
        path.unlink()
    folder.rmdir()


if __name__ == "__main__":
    main()
