"""Event-camera data: the event layout, file I/O, binning into spikes, and emulation from video.

The lowest room above the infrastructure (see :mod:`snn_cl`): it imports only ``snn_cl._atomic``
and ``snn_cl._lazy``.  Public names are imported lazily so that importing :mod:`snn_cl.events` stays cheap and each
submodule can be used on its own.
"""

from __future__ import annotations

from snn_cl._lazy import lazy_dir, lazy_getattr

from .types import (
    EVENT_DTYPE,
    FIELD_ALIASES,
    EventFileError,
    Recording,
    SensorSize,
    as_event_layout,
    empty_events,
    make_events,
    time_index,
)

# public name -> submodule that defines it
_LAZY = {
    "read_events": "io",
    "read_recording": "io",
    "iter_events": "io",
    "write_events": "io",
    "write_npz": "io",
    "write_hdf5": "io",
    "validate_events": "io",
    "downsample_events": "binning",
    "bin_events": "binning",
    "StreamingBinner": "binning",
    "bin_event_counts": "binning",
    "event_count_frames": "binning",
    "spikes_from_counts": "binning",
    "iter_spike_steps": "binning",
    "EmulatorParams": "emulator",
    "DVSEmulator": "emulator",
    "emulate_frames": "emulator",
    "upsample_frames": "flow",
    "frame_rhythm_ratio": "flow",
}

__all__ = [
    "EVENT_DTYPE",
    "FIELD_ALIASES",
    "as_event_layout",
    "EventFileError",
    "Recording",
    "SensorSize",
    "empty_events",
    "make_events",
    "time_index",
    *_LAZY,
]


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
__dir__ = lazy_dir(_LAZY, globals())
