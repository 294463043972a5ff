"""``snn-cl build-vtest-drone``: build (or reuse) the vtest-drone sequences with their oracle boxes, print their figures::

    snn-cl build-vtest-drone [--cache-dir DIR] [--rebuild] [--indices 0 1 2] [--oracle NAME|none] [--preview DIR]

The sequences come from :func:`snn_cl.pipeline.load_vtest_drone` (the same caches as the main job).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from snn_cl.data.preview import render_strip
from snn_cl.data.vtest_drone import vtest_drone_figures

# through the module, not its names: a test (or a caller) that swaps labelling.resolve_oracle is obeyed
from snn_cl.labels import labelling
from snn_cl.pipeline import load_vtest_drone


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="snn-cl build-vtest-drone",
        description="Build (or reuse) the vtest-drone sequences with their oracle boxes and print their figures.",
    )
    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="cache folder (default: snn_cl.data.default_cache_dir())"
    )
    parser.add_argument("--rebuild", action="store_true", help="rebuild even when an identical cached build exists")
    parser.add_argument("--indices", type=int, nargs="+", default=[0, 1, 2], help="which sequences (0 1 2)")
    parser.add_argument(
        "--preview", type=Path, default=None, help="write a preview strip PNG per sequence into this folder"
    )
    parser.add_argument(
        "--oracle",
        default="default",
        help="oracle that labels the RGB frames (snn_cl.labels.registry name; 'none' for no boxes)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    oracle = labelling.resolve_oracle(None if args.oracle == "none" else args.oracle)
    for index in args.indices:
        t0 = time.perf_counter()
        sequence = load_vtest_drone(
            index, args.cache_dir, progress=not args.no_progress, rebuild=args.rebuild, oracle=oracle
        )
        wall = time.perf_counter() - t0
        figures = vtest_drone_figures(sequence)
        print(
            f"{sequence.name}: {figures['events']:,} events over {figures['duration_s']:.1f} s = "
            f"{figures['events_per_s'] / 1e6:.3f} M events/s (ON {figures['on_fraction']:.2f}); bins set per 5 ms "
            f"step at half size: mean {100 * figures['bins_set_mean']:.2f}% (p10 {100 * figures['bins_set_p10']:.2f}%, "
            f"p90 {100 * figures['bins_set_p90']:.2f}%); frame rhythm {figures['frame_rhythm_ratio']:.2f}x; "
            f"corr(events, pan speed) {figures['events_pan_speed_corr']:.2f}; "
            f"pan median {figures['trajectory_pan_speed_median_px_s']:.1f} src px/s, zoom "
            f"{figures['trajectory_zoom_min']:.2f}-{figures['trajectory_zoom_max']:.2f}; RGB frames "
            f"{figures['rgb_frame_size'][0]}x{figures['rgb_frame_size'][1]}; build {figures['build_time_s']:.1f} s, "
            f"this call {wall:.1f} s"
        )
        if sequence.oracle_boxes is not None:
            print(
                f"  oracle {figures['oracle']}: people per frame mean {figures['people_per_frame_mean']:.2f} "
                f"(min {figures['people_per_frame_min']}, max {figures['people_per_frame_max']}); "
                f"{figures['oracle_ms_per_frame']:.1f} ms per frame"
            )
        if args.preview is not None:
            out = render_strip(sequence, args.preview / f"{sequence.name}.png")
            print(f"  preview: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
