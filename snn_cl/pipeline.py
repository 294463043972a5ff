"""From a data choice to labelled sequences: the one place that composes ``snn_cl.data`` with ``snn_cl.labels``.

``snn_cl.data`` builds and caches sequences without labels, ``snn_cl.labels`` runs an oracle over a
sequence's RGB frames with its own cache; this module puts the two together for every data kind,
the same way for each:

* ``vtest_drone``: the benchmark sequence from the sequence cache (built on a miss), labelled by the
  oracle, its boxes cached in ``cache_dir / "labels"`` when ``cache_dir`` is given (else the default
  label cache) -- :func:`load_vtest_drone`, :func:`build_vtest_drone`; several flights over one third
  joined into one long sequence -- :func:`load_long_vtest_drone`;
* ``synthetic``: a procedural scene (exact boxes) from the sequence cache (rendered on a miss),
  labelled by the oracle (the configs use the ground-truth oracle) -- :func:`load_synthetic`;
* ``recording``: a saved sequence folder or an event file with APS frames, labelled by the oracle --
  :func:`load_recording`.

:func:`sequence_loaders` turns a data choice (the keys of the app's ``data`` config group, as a
plain mapping) and an oracle choice (``name``, ``params``, ``tile``) into ``{index: loader}``;
:func:`prepare_sequences` runs those loaders in worker processes at once.  Both caches are keyed
exactly as before this module existed, so existing caches are reused.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from snn_cl._optional import require
from snn_cl.data.sequence import Sequence
from snn_cl.labels.base import PersonOracle

__all__ = [
    "DATA_KINDS",
    "build_vtest_drone",
    "load_long_vtest_drone",
    "load_recording",
    "load_synthetic",
    "load_vtest_drone",
    "long_vtest_drone_name",
    "make_oracle_from_choice",
    "prepare_sequences",
    "sequence_loaders",
]

#: the data kinds :func:`sequence_loaders` knows (the app's ``data.kind``)
DATA_KINDS = ("vtest_drone", "synthetic", "recording")


def load_vtest_drone(
    index: int,
    cache_dir=None,
    params=None,
    progress: bool = True,
    rebuild: bool = False,
    video=None,
    oracle="default",
    trajectory_seed: int | None = None,
) -> Sequence:
    """Sequence ``index`` (0, 1, 2) of the vtest-drone benchmark, from the cache or built and cached,
    with its oracle boxes.

    Args:
        index: 0, 1 or 2 (an ``int`` or numpy integer).
        cache_dir: sequence cache (default :func:`snn_cl.data.default_cache_dir`); the oracle's
            boxes are cached beside the sequences, in ``cache_dir / "labels"`` (default
            :func:`snn_cl.labels.labelling.default_label_cache_dir`).
        params: :class:`~snn_cl.data.VtestDroneParams`.
        progress: tqdm bars for the build and the labelling.
        rebuild: rebuild the events even when an identical build is cached (the oracle's boxes of
            identical frames stay valid and are reused).
        video: path of ``vtest.avi``.
        oracle: ``"default"`` (:func:`snn_cl.labels.registry.default_oracle`), another oracle
            name, a :class:`~snn_cl.labels.PersonOracle`, or ``None`` for no oracle boxes.
        trajectory_seed: the drone's trajectory seed, ``None`` for the benchmark's (see
            :func:`snn_cl.data.vtest_drone.load_unlabelled_vtest_drone`).
    """
    from snn_cl.data.vtest_drone import load_unlabelled_vtest_drone
    from snn_cl.labels.labelling import label_sequence, resolve_oracle

    sequence = load_unlabelled_vtest_drone(index, cache_dir, params, progress, rebuild, video, trajectory_seed)
    oracle = resolve_oracle(oracle)
    if oracle is None:
        return sequence
    labels_dir = None if cache_dir is None else Path(cache_dir) / "labels"
    return label_sequence(sequence, oracle, cache_dir=labels_dir, progress=progress)


def build_vtest_drone(
    cache_dir=None,
    progress: bool = True,
    params=None,
    rebuild: bool = False,
    video=None,
    indices=(0, 1, 2),
    oracle="default",
) -> list[Sequence]:
    """The vtest-drone sequences ``indices`` with their oracle boxes, each reused from ``cache_dir``
    when its build is identical (see :func:`load_vtest_drone`).  The oracle is resolved once; the
    label cache makes a rerun free."""
    from snn_cl.labels.labelling import resolve_oracle

    oracle = resolve_oracle(oracle)
    return [load_vtest_drone(i, cache_dir, params, progress, rebuild, video, oracle) for i in indices]


def load_synthetic(
    duration_s: float, n_people: int, seed: int, oracle: PersonOracle, progress: bool = True, cache_dir=None
) -> Sequence:
    """A synthetic scene (:func:`snn_cl.data.make_synthetic_sequence`) from the sequence cache
    (rendered on a miss, :func:`snn_cl.data.load_synthetic_sequence`), labelled by ``oracle``
    (its boxes cached in ``cache_dir / "labels"`` when ``cache_dir`` is given, else in the default
    label cache)."""
    from snn_cl.data.synthetic import load_synthetic_sequence
    from snn_cl.labels.labelling import label_sequence

    sequence = load_synthetic_sequence(float(duration_s), int(n_people), seed, cache_dir=cache_dir, progress=progress)
    labels_dir = None if cache_dir is None else Path(cache_dir) / "labels"
    return label_sequence(sequence, oracle, cache_dir=labels_dir, progress=progress)


def load_recording(path, oracle: PersonOracle, sort: bool = False, progress: bool = True) -> Sequence:
    """A saved sequence folder, or an event file with APS frames (``Sequence.from_recording``),
    labelled by ``oracle`` (cached)."""
    from snn_cl.data.sequence import load_sequence
    from snn_cl.events import read_recording
    from snn_cl.labels.labelling import label_sequence

    sequence = (
        load_sequence(path) if Path(path).is_dir() else Sequence.from_recording(read_recording(path, sort=bool(sort)))
    )
    return label_sequence(sequence, oracle, progress=progress)


def long_vtest_drone_name(index: int, trajectory_seeds) -> str:
    """``vtest-drone-<index>-t<s1>+<s2>+...``: the name of a concatenation of flights over one third."""
    return f"vtest-drone-{int(index)}-t" + "+".join(str(int(s)) for s in trajectory_seeds)


def load_long_vtest_drone(index: int, trajectory_seeds, load_flight: Callable[[int], Sequence]) -> Sequence:
    """The flights ``load_flight(seed)`` of vtest-drone third ``index`` for each of ``trajectory_seeds``,
    in that order, joined into one unshuffled sequence (:func:`snn_cl.data.sequence.concatenate_sequences`,
    one frame period between flights), named by :func:`long_vtest_drone_name`.

    Each flight is built, labelled and cached on its own (``load_flight`` is
    :func:`load_vtest_drone` for one trajectory seed); the concatenation is cheap and not cached.
    """
    from snn_cl.data.sequence import concatenate_sequences

    seeds = [int(s) for s in trajectory_seeds]
    if not seeds:
        raise ValueError(f"vtest-drone sequence {index}: a list of trajectory seeds must not be empty")
    return concatenate_sequences([load_flight(s) for s in seeds], name=long_vtest_drone_name(index, seeds))


def make_oracle_from_choice(oracle: Mapping) -> PersonOracle:
    """The oracle an oracle choice names: ``{"name": ..., "params": {...}, "tile": ...}`` (the app's
    ``oracle`` config group as a plain mapping) through :func:`snn_cl.labels.registry.make_oracle`."""
    from snn_cl.labels.registry import make_oracle

    return make_oracle(str(oracle["name"]), tile=oracle.get("tile"), **dict(oracle.get("params") or {}))


def sequence_loaders(data: Mapping, oracle: Mapping, progress: bool = True) -> dict[int, Callable[[], Sequence]]:
    """``{index: callable}`` building (or loading from the caches) each sequence of
    ``data["sequences"]``, labelled by the oracle ``oracle`` names (made afresh by each call).

    ``data`` holds the app's ``data`` config keys as plain values: ``kind`` (one of
    :data:`DATA_KINDS`), ``sequences``; for ``vtest_drone`` also ``emulator`` (``"davis346"`` or
    ``"textbook"``), ``trajectory_seeds``, ``zoom_range``, ``pan_speed_px_s`` and ``cache_dir`` (each
    may be absent or ``None``: the benchmark's flight); for
    ``synthetic`` ``duration_s``, ``n_people`` and ``cache_dir`` (may be absent or ``None``); for ``recording`` ``sort`` (optional).

    An entry of ``trajectory_seeds`` is one trajectory seed, or a list of them: the flights over
    that third with these seeds, in order, as one sequence (:func:`load_long_vtest_drone`; the
    long-learning variant ``data=vtest_drone_long``).
    """
    kind = data["kind"]
    if kind not in DATA_KINDS:
        raise ValueError(f"data kind must be one of {DATA_KINDS}, got {kind!r}")

    def make_oracle():
        return make_oracle_from_choice(oracle)

    loaders = {}
    for i, item in enumerate(data["sequences"]):
        if kind == "vtest_drone":
            trajectories = data.get("trajectory_seeds")
            trajectory = None if trajectories is None else trajectories[i]

            def load(index=int(item), trajectory=trajectory):
                from snn_cl.data import VtestDroneParams
                from snn_cl.events.emulator import EmulatorParams

                flight_params = {}
                if data.get("zoom_range") is not None:
                    flight_params["zoom_range"] = tuple(float(z) for z in data["zoom_range"])
                if data.get("pan_speed_px_s") is not None:
                    flight_params["pan_speed_px_s"] = float(data["pan_speed_px_s"])
                params = (
                    VtestDroneParams(**flight_params)
                    if data["emulator"] == "davis346"
                    else VtestDroneParams(emulator=EmulatorParams(), **flight_params)
                )
                labeller = make_oracle()  # one oracle for every flight of a long sequence

                def flight(seed):
                    return load_vtest_drone(
                        index,
                        cache_dir=data.get("cache_dir"),
                        params=params,
                        progress=progress,
                        oracle=labeller,
                        trajectory_seed=None if seed is None else int(seed),
                    )

                if isinstance(trajectory, (list, tuple)):
                    return load_long_vtest_drone(index, [int(s) for s in trajectory], flight)
                return flight(trajectory)
        elif kind == "synthetic":

            def load(seed=int(item)):
                return load_synthetic(
                    data["duration_s"], data["n_people"], seed, make_oracle(), progress, data.get("cache_dir")
                )
        else:

            def load(path=str(item)):
                return load_recording(path, make_oracle(), bool(data.get("sort", False)), progress)

        loaders[i] = load
    return loaders


def _prepare_sequence(data: dict, oracle: dict, index: int) -> Sequence:
    """Worker process of :func:`prepare_sequences`: build (or load) and label one sequence, one thread."""
    cv2 = require("cv2", "preparing sequences (snn_cl.pipeline)")
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    return sequence_loaders(data, oracle, progress=False)[index]()


def prepare_sequences(data: Mapping, oracle: Mapping, loaders: dict, workers: int, progress: bool = True) -> dict:
    """Build (or load) and label the sequences of ``loaders`` in ``workers`` processes at once.

    ``data`` and ``oracle`` are the plain mappings ``loaders`` came from (:func:`sequence_loaders`):
    each worker process makes its own loaders from them.  A vtest-drone build (optical flow,
    emulator) keeps ~1.3 cores busy and the oracle ~1.6, each with idle stretches; one
    single-threaded process per sequence fills both cores (docs/eval.md has the measured first run).
    The sequences are the same as built one after another (builds and labels are deterministic and
    land in the same caches; tested).  ``workers <= 1`` keeps the lazy loaders (a fold loads its
    sequence when it first needs it).  Returns loaders that hand out the prepared sequences.
    """
    import multiprocessing

    workers = min(int(workers), len(loaders))
    # inside a launcher's worker process (joblib's loky, ...) the launcher already runs jobs in
    # parallel, and its start method need not be one a child can use: load lazily there
    if workers <= 1 or multiprocessing.parent_process() is not None:
        return loaders
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm.auto import tqdm

    from snn_cl.assets import asset_path

    # the assets once, here: workers fetching the same missing file at once would race
    if data["kind"] == "vtest_drone":
        asset_path("vtest.avi")
    make_oracle_from_choice(oracle)
    data, oracle = dict(data), dict(oracle)
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_prepare_sequence, data, oracle, key): key for key in loaders}
        bar = tqdm(
            as_completed(futures),
            total=len(futures),
            disable=not progress,
            unit="sequence",
            desc=f"building and labelling {len(futures)} sequences ({workers} processes)",
        )
        prepared = {futures[f]: f.result() for f in bar}
    return {key: (lambda seq=prepared[key]: seq) for key in loaders}
