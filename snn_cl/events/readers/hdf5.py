"""HDF5 event files through ``h5py``.

Layouts read: one dataset per column (``t, x, y, p``; aliases ``ts``/``timestamp`` and
``polarity``/``pol``) at the root or under the group ``events/``, or one compound dataset
``events`` with those fields.  The sensor size comes from ``width``/``height`` or
``sensor_size`` (width, height) attributes of the group or the root.  A ``t_offset`` dataset
or attribute (DSEC's layout) is added to ``t``.  Streaming slices the datasets, so memory is
one chunk whatever the file size.
"""

from __future__ import annotations

import numpy as np

from ..types import EventFileError, SensorSize
from . import FIELDS, RawHeader, one_length_1d

_ALIASES = {"t": ("t", "ts", "timestamp", "timestamps"), "x": ("x",), "y": ("y",), "p": ("p", "polarity", "pol")}


def _find_columns(path, handle):
    import h5py

    candidates = [handle]
    if isinstance(handle.get("events"), h5py.Group):
        candidates.insert(0, handle["events"])
    for group in candidates:
        found = {}
        for key, names in _ALIASES.items():
            name = next((n for n in names if isinstance(group.get(n), h5py.Dataset)), None)
            if name is not None:
                found[key] = group[name]
        if len(found) == 4:
            return group, found, None
    compound = handle.get("events")
    if isinstance(compound, h5py.Dataset) and compound.dtype.names:
        names = compound.dtype.names
        mapping = {key: next((n for n in aliases if n in names), None) for key, aliases in _ALIASES.items()}
        if all(mapping.values()):
            return handle, None, (compound, mapping)
    raise EventFileError(
        path,
        "HDF5 file has no event datasets: expected datasets t, x, y, p at the "
        "root or under 'events/', or a compound dataset 'events'",
    )


def _sensor_size(path, *nodes):
    for node in nodes:
        attrs = node.attrs
        try:
            if "width" in attrs and "height" in attrs:
                return SensorSize(int(np.asarray(attrs["width"]).item()), int(np.asarray(attrs["height"]).item()))
            if "sensor_size" in attrs:
                size = np.asarray(attrs["sensor_size"]).ravel()
                return SensorSize(int(size[0]), int(size[1]))
        except (ValueError, IndexError, TypeError) as exc:
            raise EventFileError(path, f"HDF5 sensor size attribute is invalid: {exc}") from None
    return None


def _t_offset(path, group, handle):
    for node in (group, handle):
        if "t_offset" in node:
            value = np.asarray(node["t_offset"][()])
        elif "t_offset" in node.attrs:
            value = np.asarray(node.attrs["t_offset"])
        else:
            continue
        if value.size != 1 or not np.issubdtype(value.dtype, np.integer):
            raise EventFileError(
                path, f"HDF5 't_offset' must be one integer (µs), got {value.dtype} of shape {value.shape}"
            )
        return int(value.item())
    return 0


def open_stream(path, chunk_events: int):
    import h5py

    handle = h5py.File(path, "r")
    try:
        group, columns, compound = _find_columns(path, handle)
        sensor = _sensor_size(path, group, handle)
        offset = _t_offset(path, group, handle)
        if columns is not None:
            lengths = {key: ds.shape for key, ds in columns.items()}
            if not one_length_1d(lengths):
                raise EventFileError(path, f"HDF5 event datasets must be 1-D of one length, got shapes {lengths}")
            n = lengths["t"][0]
        else:
            dataset, mapping = compound
            if dataset.ndim != 1:
                raise EventFileError(path, f"HDF5 'events' dataset must be 1-D, got shape {dataset.shape}")
            n = dataset.shape[0]
    except BaseException:
        handle.close()
        raise
    metadata = {"format": "hdf5", "group": group.name}
    if offset:
        metadata["t_offset"] = offset

    def chunks():
        with handle:
            for start in range(0, n, chunk_events):
                stop = min(n, start + chunk_events)
                if columns is not None:
                    chunk = {key: columns[key][start:stop] for key in FIELDS}
                else:
                    block = dataset[start:stop]
                    chunk = {key: block[mapping[key]] for key in FIELDS}
                if offset:
                    chunk["t"] = chunk["t"].astype(np.int64) + offset
                yield chunk

    return RawHeader(sensor, metadata), chunks()
