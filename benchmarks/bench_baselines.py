"""Cost of the CNN baselines on vtest-drone: training seconds per epoch and inference ms per frame.

For each modality (RGB, DVS) on the learning sequence ``--sequence`` (default-oracle labels, cached
after the first labelling): the frames' preparation time, ``--epochs`` epochs of
:func:`snn_cl.baselines.train_baseline` (the default schedule's batches) and
:func:`snn_cl.baselines.predict_boxes` over the sequence's frames, at ``--threads`` torch threads.
The 1-minute load average is printed before and after: the figures mean something only on a quiet
machine.

    SNN_CL_ASSETS=/work/shared/data .venv/bin/python benchmarks/bench_baselines.py --threads 1 2
"""

from __future__ import annotations

import argparse
import os
import time

import torch


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sequence", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)

    from snn_cl.baselines import BaselineConfig, frame_set, predict_boxes, train_baseline
    from snn_cl.pipeline import load_vtest_drone

    sequence = load_vtest_drone(args.sequence, oracle="default", progress=False)
    for modality in ("rgb", "dvs"):
        t0 = time.perf_counter()
        frames = frame_set(sequence, modality)
        prepare = time.perf_counter() - t0
        for threads in args.threads:
            torch.set_num_threads(threads)
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            trained = train_baseline(frames, BaselineConfig(modality=modality, epochs=args.epochs), progress=False)
            train = (time.perf_counter() - t0) / args.epochs
            t0 = time.perf_counter()
            predict_boxes(trained, frames)
            infer = 1e3 * (time.perf_counter() - t0) / len(frames)
            print(
                f"cnn-{modality} on {sequence.name} ({len(frames)} frames {frames.size[0]}x{frames.size[1]}, "
                f"{trained.model.parameter_bytes() / 1e3:.0f} KB), {threads} thread(s), load {load:.2f}->"
                f"{os.getloadavg()[0]:.2f}: frames {prepare:.1f} s, training {train:.1f} s/epoch, "
                f"inference {infer:.1f} ms/frame",
                flush=True,
            )


if __name__ == "__main__":
    main()
