"""Emulator realism against a real sensor, as a figure.

Emulates events from the APS frames of the real DAVIS346 recording ``davis346_street.aedat4``
(through the asset lookup), with the emulator's textbook defaults and with its calibrated
``EmulatorParams.davis346()`` preset, and compares each with the recording's own events: per-pixel
event-count maps side by side, per-pixel count scatter, and the event rate over time.

    python experiments/emulator_realism.py --out outputs/emulator_realism

writes ``emulator_realism.png`` and ``emulator_realism.json`` (the numbers in the figure).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from snn_cl._atomic import atomic_path
from snn_cl.assets import asset_path
from snn_cl.events import EmulatorParams, read_recording
from snn_cl.events.calibration import RealComparison, _pixel_counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/emulator_realism"))
    parser.add_argument("--upsample", type=int, default=4, help="DIS-flow steps per APS frame interval")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    rec = read_recording(asset_path("davis346_street.aedat4"))
    comparison = RealComparison(rec.frames, rec.frame_times, rec.events, upsample=args.upsample)
    h, w = comparison.height, comparison.width
    settings = {"defaults": EmulatorParams(), "calibrated (davis346 preset)": EmulatorParams.davis346()}
    real_map = comparison.real_counts[None].reshape(h, w)
    t0 = comparison.frame_times[0]
    rate_t = (np.arange(comparison.real_rate.size) + 0.5) * comparison.time_step_us / 1e6

    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    vmax = np.percentile(real_map[real_map > 0], 99)
    axes[0, 0].imshow(real_map, cmap="magma", vmin=0, vmax=vmax)
    axes[0, 0].set_title(f"real DAVIS346 events: {comparison.n_real[None]:,}")
    axes[1, 2].plot(rate_t, comparison.real_rate, "k-", label="real")
    figures = {}
    for col, (name, params) in enumerate(settings.items(), start=1):
        report = comparison.evaluate(params)
        emulated = comparison.emulate(params)
        emap = _pixel_counts(emulated, h, w).reshape(h, w)
        figures[name] = {
            k: report[k]
            for k in (
                "n_real",
                "n_emulated",
                "count_ratio",
                "count_ratio_on",
                "count_ratio_off",
                "correlation",
                "rate_correlation",
            )
        }
        axes[0, col].imshow(emap, cmap="magma", vmin=0, vmax=vmax * report["count_ratio"])
        axes[0, col].set_title(f"emulated, {name}\n{len(emulated):,} events, ratio {report['count_ratio']:.2f}")
        axes[1, col - 1].scatter(real_map.ravel(), emap.ravel(), s=2, alpha=0.3)
        axes[1, col - 1].set_xlabel("real events per pixel")
        axes[1, col - 1].set_ylabel("emulated events per pixel")
        axes[1, col - 1].set_title(f"{name}: per-pixel r = {report['correlation']:.3f}")
        rate = np.bincount(
            np.clip((emulated["t"] - t0 - 1) // comparison.time_step_us, 0, rate_t.size - 1), minlength=rate_t.size
        )
        axes[1, 2].plot(rate_t, rate, label=f"{name} (r = {report['rate_correlation']:.2f})")
    for ax in axes[0]:
        ax.axis("off")
    axes[1, 2].set_xlabel("time (s)")
    axes[1, 2].set_ylabel(f"events per {comparison.time_step_us / 1000:.0f} ms")
    axes[1, 2].legend(fontsize=8)
    axes[1, 2].set_title("event rate over time")
    fig.suptitle("DVS emulator vs the real DAVIS346 recording of the same scene")
    fig.tight_layout()
    png = args.out / "emulator_realism.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    with atomic_path(args.out / "emulator_realism.json") as tmp:
        tmp.write_text(json.dumps(figures, indent=2))
    print(json.dumps(figures, indent=2))
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
