"""snn_cl: continual people detection from event-camera data with a convolutional SNN trained by STDP.

Subpackages: ``snn_cl.events`` (I/O, binning, emulation), ``snn_cl.data`` (sequences, benchmarks),
``snn_cl.nn`` (neurons, layers, plasticity, readout), ``snn_cl.labels`` (oracles, label maps),
``snn_cl.learn`` (the continual learner), ``snn_cl.eval`` (post-processing, metrics, plots).
The whole system as one module is :class:`snn_cl.ContinualDetector` (imported lazily).
"""
from __future__ import annotations


def __getattr__(name):
    if name in ("ContinualDetector", "LearnerConfig"):
        from snn_cl.learn import detector

        return getattr(detector, name)
    raise AttributeError(f"module 'snn_cl' has no attribute {name!r}")
