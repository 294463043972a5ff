"""Throughput of the data sources: synthetic scenes, a vtest-drone slice, Sequence save/load.

Prints ratios, never asserts: real-time factor (simulated s / wall s), emulated frames/s,
events/s, MB/s.  Figures on a shared 2-core machine are noisy; rerun before quoting.

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_data.py [--vtest-frames 50] [--full]

``--full`` also builds the whole benchmark (three sequences) into a temporary cache and reports
each sequence's figures (event count, events/s, bins set per 5 ms step, build time).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import shutil
import tempfile
import time
from pathlib import Path


def bench_synthetic(duration_s: float, n_people: int) -> None:
    from snn_cl.data.synthetic import make_synthetic_sequence

    t0 = time.perf_counter()
    seq = make_synthetic_sequence(duration_s, n_people=n_people, seed=0)
    wall = time.perf_counter() - t0
    frames = int(round(duration_s * 500)) + 1
    print(
        f"synthetic {duration_s:.0f} s, {n_people} people, 346x260 @ 500 fps: wall {wall:.2f} s, "
        f"real-time factor {duration_s / wall:.2f}, {frames / wall:.0f} rendered+emulated frames/s, "
        f"{seq.events.size:,} events = {seq.events_per_second / 1e6:.3f} M events/s simulated, "
        f"{seq.events.size / wall / 1e6:.3f} M events/s produced"
    )
    return seq


def bench_save_load(seq) -> None:
    from snn_cl.data.sequence import load_sequence, save_sequence

    tmp = Path(tempfile.mkdtemp(prefix="bench_data_"))
    try:
        t0 = time.perf_counter()
        save_sequence(seq, tmp / "seq")
        t_save = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (tmp / "seq").rglob("*") if p.is_file()) / 1e6
        t0 = time.perf_counter()
        loaded = load_sequence(tmp / "seq")
        t_load = time.perf_counter() - t0
        assert loaded == seq
        raw = (seq.events.nbytes + seq.frames.nbytes) / 1e6
        print(
            f"save/load {seq.name}: {raw:.1f} MB in memory, {size:.1f} MB on disk; save {raw / t_save:.0f} MB/s, "
            f"load {raw / t_load:.0f} MB/s (exact round trip checked)"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_vtest_slice(n_frames: int) -> None:
    from snn_cl.data.vtest_drone import build_vtest_drone_sequence, vtest_drone_figures

    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.enable()
    seq = build_vtest_drone_sequence((0, n_frames), seed=0, progress=False)
    profile.disable()
    wall = time.perf_counter() - t0
    figures = vtest_drone_figures(seq)
    simulated = seq.duration_us * 1e-6
    n_emulated = (n_frames - 1) * 20 + 1
    print(
        f"vtest-drone slice 0-{n_frames - 1} (346x260, DIS 20x): wall {wall:.2f} s, real-time factor "
        f"{simulated / wall:.3f}, {n_emulated / wall:.0f} emulated frames/s, {figures['events']:,} events = "
        f"{figures['events_per_s'] / 1e6:.3f} M events/s, bins set per 5 ms step at 173x130 "
        f"{100 * figures['bins_set_mean']:.2f}%"
    )
    stats = pstats.Stats(profile)
    total = max(sum(v[3] for k, v in stats.stats.items() if k[2] == "build_vtest_drone_sequence"), 1e-9)
    parts = {
        "flow interpolation (upsample_frames)": ("flow.py", None),
        "crop + anti-alias (crop_window)": ("trajectory.py", "crop_window"),
        "DVS emulator (feed)": ("emulator.py", "feed"),
        "video decode (VideoCapture.read)": ("~", "<method 'read' of 'cv2.VideoCapture' objects>"),
    }
    for label, (file, func) in parts.items():
        cum = 0.0
        for (f, _, name), v in stats.stats.items():
            if file == "flow.py" and f.endswith("flow.py") and name in ("prepare", "interpolate"):
                cum += v[3]
            elif func is not None and f.endswith(file) and name == func:
                cum += v[3]
        print(f"  {label}: {100 * cum / total:.0f}% of the build")


def bench_full() -> None:
    from snn_cl.data.vtest_drone import vtest_drone_figures
    from snn_cl.pipeline import build_vtest_drone

    tmp = Path(tempfile.mkdtemp(prefix="bench_vtest_"))
    try:
        t0 = time.perf_counter()
        sequences = build_vtest_drone(cache_dir=tmp, progress=True)
        wall = time.perf_counter() - t0
        for seq in sequences:
            f = vtest_drone_figures(seq)
            print(
                f"{f['name']}: {f['events']:,} events, {f['events_per_s'] / 1e6:.3f} M events/s, bins set "
                f"{100 * f['bins_set_mean']:.2f}% (p10 {100 * f['bins_set_p10']:.2f}%, p90 {100 * f['bins_set_p90']:.2f}%), "
                f"build {f['build_time_s']:.0f} s, real-time factor {f['duration_s'] / f['build_time_s']:.3f}"
            )
        t0 = time.perf_counter()
        build_vtest_drone(cache_dir=tmp, progress=False)
        print(f"full build {wall:.0f} s; cached reload of all three {time.perf_counter() - t0:.1f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--synthetic-seconds", type=float, default=5.0)
    parser.add_argument("--people", type=int, default=2)
    parser.add_argument("--vtest-frames", type=int, default=50)
    parser.add_argument("--full", action="store_true", help="also build the full benchmark into a temporary cache")
    args = parser.parse_args()
    seq = bench_synthetic(args.synthetic_seconds, args.people)
    bench_save_load(seq)
    bench_vtest_slice(args.vtest_frames)
    if args.full:
        bench_full()


if __name__ == "__main__":
    main()
