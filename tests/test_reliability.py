"""Reliability: nothing runs that the user did not write, nothing is lost, nothing passes unchecked.

Hostile and damaged files (a checkpoint whose pickle calls ``os.system``, truncated / empty /
CRC-flipped archives), bad configs refused in one line before any work, concurrent runs in one
folder, kill -9, a read-only folder and a full disk (a fake ``ENOSPC``), the detector's inputs.
Everything runs on tiny synthetic data.  ``experiments/reliability_cases.py`` drives the same
cases through the command line and counts how each ends.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from snn_cl.learn import ContinualDetector, InputSettings, learn_sequence


@pytest.fixture(autouse=True)
def notices_on_stderr():
    """The package's warnings on stderr, one line each, as the app's console shows them (the notices
    these tests read: a file recomputed, set aside, refused)."""
    import logging

    class Stderr(logging.Handler):
        def emit(self, record):
            print(self.format(record), file=sys.stderr)

    handler = Stderr(logging.WARNING)
    logger = logging.getLogger("snn_cl")
    logger.addHandler(handler)
    yield
    logger.removeHandler(handler)


SMALL = dict(height=40, width=50, kernel_size=10, stride=5, n_kernels=8, readout_kernel=4, init_std=0.05)


def _tiny_sequence(seed=0, duration=0.3):
    from snn_cl.data.synthetic import SyntheticParams, make_synthetic_sequence

    return make_synthetic_sequence(duration, 1, seed, params=SyntheticParams(sensor_width=100, sensor_height=80))


class _Evil:
    """Unpickled, it calls os.system: what a crafted checkpoint would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _write_evil(path: Path, marker: Path, header: dict | None = None) -> None:
    torch.save({"detector": _Evil(marker), "step": 3, "extra": {}, "torch_rng": torch.get_rng_state()}, path)
    if header is not None:  # the header of a real checkpoint copied in: the pickle must still not run
        from snn_cl._stored import HEADER_MEMBER

        with zipfile.ZipFile(path, "a") as archive:
            top = archive.namelist()[0].split("/", 1)[0]
            archive.writestr(f"{top}/{HEADER_MEMBER}", json.dumps(header))


@pytest.fixture
def checkpoint_of_a_short_run(tmp_path, one_thread):
    """A real checkpoint after 30 steps of a small learner, and its fingerprint."""
    path = tmp_path / "checkpoint.pt"
    learn_sequence(
        ContinualDetector(**SMALL),
        _tiny_sequence(),
        progress=False,
        checkpoint=path,
        checkpoint_every=10,
        inputs=InputSettings(max_steps=30),
        fingerprint="fp-1",
    )
    return path


# ------------------------------------------------------------------------------- no code runs
def test_a_checkpoint_whose_pickle_calls_os_system_is_never_run(tmp_path, capsys, one_thread):
    from snn_cl.learn.observers import Checkpoints, History

    marker = tmp_path / "ran"
    path = tmp_path / "checkpoint.pt"
    detector = ContinualDetector(**SMALL)
    before = {k: v.clone() for k, v in detector.state_dict().items()}
    for header in (None, {"fingerprint": "fp-1"}):  # without a header; with the run's own fingerprint
        _write_evil(path, marker, header)
        assert Checkpoints(path, History(detector), fingerprint="fp-1").resume(detector) == (0, None)
        assert not marker.exists()
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and "starting afresh" in err[0]
    assert all(torch.equal(v, detector.state_dict()[k]) for k, v in before.items())
    # even with no fingerprint to compare, the state is read with weights_only=True
    from snn_cl._stored import StoredFileError, load_torch_state

    with pytest.raises(StoredFileError, match="more than tensors"):
        load_torch_state(path)
    assert not marker.exists()


def test_a_malicious_checkpoint_in_a_finished_run_is_refused_by_stored_folds(tmp_path):
    from snn_cl._stored import StoredFileError
    from snn_cl.app import stored_detector_state

    fold = tmp_path / "seed0" / "fold0"
    fold.mkdir(parents=True)
    (fold / "learn.json").write_text(json.dumps({"fingerprint": "fp-1"}))
    marker = tmp_path / "ran"
    _write_evil(fold / "checkpoint.pt", marker, {"fingerprint": "fp-1"})
    with pytest.raises(StoredFileError, match="checkpoint.pt"):
        stored_detector_state(fold)
    _write_evil(fold / "checkpoint.pt", marker, {"fingerprint": "fp-other"})
    with pytest.raises(StoredFileError, match="another learning run"):
        stored_detector_state(fold)
    assert not marker.exists()


def test_a_malicious_cnn_checkpoint_is_set_aside_before_it_is_unpickled(tmp_path, capsys):
    from snn_cl.baselines import BaselineConfig, frame_set, train_baseline

    marker = tmp_path / "ran"
    path = tmp_path / "cnn.pt"
    config = BaselineConfig(modality="dvs", epochs=1, batch_size=4)
    _write_evil(path, marker, {"config": config.to_dict()})
    frames = frame_set(_tiny_sequence(duration=0.5), "dvs", downsample=2, label_source="ground_truth")
    trained = train_baseline(frames, config, checkpoint=path, progress=False)
    assert not marker.exists() and len(trained.history["loss"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "training from the first epoch" in err[0]
    from snn_cl._stored import load_torch_state

    state, header = load_torch_state(path)  # replaced by a real one, loadable without code
    assert header["config"] == config.to_dict() and state["epoch"] == 1


def test_no_torch_load_in_the_package_may_run_code():
    """Every torch.load in snn_cl and experiments passes weights_only=True; no pickle, no allow_pickle."""
    import re

    root = Path(__file__).resolve().parents[1]
    offenders = []
    for path in [*root.joinpath("snn_cl").rglob("*.py"), *root.joinpath("experiments").rglob("*.py")]:
        text = path.read_text()
        for match in re.finditer(r"torch\.load\(([^)]*)\)", text):
            if "weights_only=True" not in match.group(1):
                offenders.append(f"{path.name}: {match.group(0)}")
        if re.search(r"allow_pickle=True|^import pickle|pickle\.loads?\(", text, re.M) and path.name != "_stored.py":
            offenders.append(f"{path.name}: pickle")
    assert offenders == []


# ------------------------------------------------------------------------- damaged checkpoints
def _flip_a_byte_of(path: Path, member_suffix: str) -> None:
    with zipfile.ZipFile(path) as archive:
        info = next(i for i in archive.infolist() if i.filename.endswith(member_suffix))
    data = bytearray(path.read_bytes())
    name_len = int.from_bytes(data[info.header_offset + 26 : info.header_offset + 28], "little")
    extra_len = int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little")
    data[info.header_offset + 30 + name_len + extra_len + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["random", "truncated", "empty", "{}", "CRC-flipped", "another run", "a list"])
def test_a_damaged_checkpoint_is_not_resumed_and_named_in_one_line(checkpoint_of_a_short_run, damage, capsys):
    from snn_cl._stored import write_torch_state
    from snn_cl.learn.observers import Checkpoints, History

    path = checkpoint_of_a_short_run
    capsys.readouterr()
    if damage == "random":
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "{}":
        write_torch_state(path, {}, {"fingerprint": "fp-1"})
    elif damage == "a list":
        torch.save([1, 2], path)
    elif damage == "CRC-flipped":
        _flip_a_byte_of(path, "/data/0")
    detector = ContinualDetector(**SMALL)
    before = {k: v.clone() for k, v in detector.state_dict().items()}
    fingerprint = "fp-2" if damage == "another run" else "fp-1"
    assert Checkpoints(path, History(detector), fingerprint=fingerprint).resume(detector) == (0, None)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "starting afresh" in err[0], err
    assert all(torch.equal(v, detector.state_dict()[k]) for k, v in before.items())


def test_a_checkpoint_resumes_with_its_wall_time_and_reads_without_code(checkpoint_of_a_short_run):
    from snn_cl._stored import load_torch_state, read_torch_header

    header = read_torch_header(checkpoint_of_a_short_run)
    assert header["fingerprint"] == "fp-1" and header["step"] == 30
    state, _ = load_torch_state(checkpoint_of_a_short_run, fingerprint="fp-1")
    assert state["step"] == 30 and state["extra"]["wall_s"] > 0
    # an ordinary torch file for anyone: torch.load reads it, the header member aside
    assert torch.load(checkpoint_of_a_short_run, weights_only=True)["step"] == 30


def test_learning_statistics_count_every_resumed_part(tmp_path, one_thread):
    seq = _tiny_sequence()
    path = tmp_path / "checkpoint.pt"
    first = learn_sequence(
        ContinualDetector(**SMALL),
        seq,
        progress=False,
        checkpoint=path,
        checkpoint_every=10,
        inputs=InputSettings(max_steps=30),
    )
    rest = learn_sequence(ContinualDetector(**SMALL), seq, progress=False, checkpoint=path, checkpoint_every=10)
    assert rest.steps_this_run == rest.steps - 30
    assert rest.simulated_s == pytest.approx(rest.steps * 0.005) and rest.wall_s > first.wall_s
    assert rest.real_time_factor == pytest.approx(rest.simulated_s / rest.wall_s)
    # killed after the last checkpoint (in the test phase): the rerun steps no more, the figures stay whole
    again = learn_sequence(ContinualDetector(**SMALL), seq, progress=False, checkpoint=path)
    assert again.steps_this_run == 0 and again.simulated_s == rest.simulated_s
    assert again.wall_s == pytest.approx(rest.wall_s, rel=1e-3) and again.real_time_factor > 0


# ------------------------------------------------------------------------- the detector's inputs
def _step_inputs(det, good, label):
    return {
        "a NaN label": (good, torch.where(label > 0, torch.tensor(float("nan")), label)),
        "a non-binary label": (good, label * 2),
        "a label of the wrong shape": (good, torch.zeros(3, 3)),
        "a label that is text": (good, "person"),
        "a meta-tensor label": (good, torch.empty(det.grid, device="meta")),
        "spikes of the wrong shape": (torch.zeros(3, 40, 50, dtype=torch.bool), label),
        "spikes as a numpy array": (good.numpy(), label),
        "spikes on the meta device": (torch.empty(2, 40, 50, device="meta"), label),
        "non-binary spikes": (good.float() * 3, label),
    }


@pytest.mark.parametrize(
    "case",
    [
        "a NaN label",
        "a non-binary label",
        "a label of the wrong shape",
        "a label that is text",
        "a meta-tensor label",
        "spikes of the wrong shape",
        "spikes as a numpy array",
        "spikes on the meta device",
        "non-binary spikes",
    ],
)
def test_step_refuses_a_bad_input_before_it_touches_any_state(case, one_thread):
    det = ContinualDetector(**SMALL)
    good = torch.rand(2, 40, 50, generator=torch.Generator().manual_seed(0)) < 0.1
    label = torch.zeros(det.grid)
    label[2:4, 3:5] = 1
    for _ in range(3):
        det.step(good, label)
    before = {k: v.clone() for k, v in det.state_dict().items()}
    adam = [s["exp_avg"].clone() for s in det.optimizer.state.values()]
    spikes, bad_label = _step_inputs(det, good, label)[case]
    with pytest.raises((ValueError, TypeError), match=r"ContinualDetector\.step|ConvDLBP"):
        det.step(spikes, bad_label)
    assert all(torch.equal(v, det.state_dict()[k]) for k, v in before.items())
    assert all(torch.equal(a, s["exp_avg"]) for a, s in zip(adam, det.optimizer.state.values()))
    # the refused label is not held: the next good steps run as if the bad input never came
    twin = ContinualDetector(**SMALL)
    for _ in range(3):
        twin.step(good, label)
    for _ in range(3):
        assert torch.equal(det.step(good), twin.step(good))


# ----------------------------------------------------------------------- the app: bad configs
QUICK = ["data=synthetic", "data.duration_s=0.3", "progress=false", "tensorboard=false", "prepare_workers=1"]


def _cfg(*overrides, cache=None):
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR

    extra = [f"data.cache_dir={cache}"] if cache is not None and not any("cache_dir" in o for o in overrides) else []
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[*QUICK, *extra, *overrides])


@pytest.fixture(scope="module")
def scene_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("scenes")


@pytest.mark.parametrize(
    "override,key",
    [
        ("data.folds=5", "data.folds"),
        ("data.folds=[]", "data.folds"),
        ("data.folds=[[0,1,1]]", r"data.folds\[0\]"),
        ("data.sequences=3", "data.sequences"),
        ("data.sequences=[]", "data.sequences"),
        ("data.sequences=[a,b]", r"data.sequences\[0\]"),
        ("data.sequences=[-1,0]", r"data.sequences\[0\]"),
        ("data.sequences=[0.5,1.7]", r"data.sequences\[0\]"),
        ("data.sequences=[0,true]", r"data.sequences\[1\]"),
        ("+oracle.params.foo=1", "oracle.params"),
        ("oracle.params=3", "oracle.params"),
        ("oracle.tile=abc", "oracle.tile"),
        ("model.stride=1000", "model.stride"),
        ("model.kernel_size=130", "model.kernel_size"),  # the 173 x 130 input's smaller side: one row of cells
        ("model.readout_kernel=1000", "model.readout_kernel"),
        ("model.n_kernels=100000000", "model.n_kernels"),
        ("model.window_steps=1000000000", "model.window_steps"),
        ("learner.lr=1e300", "learner.lr"),
        ("data.downsample=1000", "data.downsample"),
        ("eval.n_thresholds=1000000000", "eval.n_thresholds"),
        ("data.cache_dir=/proc/no-such-folder", "data.cache_dir"),
        ("data.cache_dir=FILE", "data.cache_dir"),
    ],
)
def test_a_config_that_cannot_work_is_refused_in_one_line_before_any_work(tmp_path, override, key):
    from snn_cl.app import ConfigError, run

    file = tmp_path / "a-file"
    file.write_text("not a folder\n")
    with pytest.raises(ConfigError, match=rf"^config key {key}") as info:
        run(_cfg(override.replace("FILE", str(file)), cache=tmp_path / "cache"), tmp_path / "run")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "run").exists()  # nothing was built or written


def test_the_memory_refusal_gives_the_estimate_and_what_the_machine_has(tmp_path):
    from snn_cl.app import ConfigError, run

    with pytest.raises(
        ConfigError, match=r"model\.n_kernels: the learner would need about [0-9.]+ [KMGTPE]B of memory .* available"
    ):
        run(_cfg("model.n_kernels=100000000", cache=tmp_path), tmp_path / "run")


@pytest.mark.parametrize("kind", ["missing", "empty", "random", "text", "empty folder", "truncated"])
def test_a_recording_that_cannot_be_read_is_refused_in_one_line_naming_it(tmp_path, kind, davis346_path):
    from snn_cl.app import ConfigError, run

    path = {"empty folder": tmp_path / "folder"}.get(kind, tmp_path / f"{kind}.aedat4")
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(100_000))
    elif kind == "text":
        path.write_text("t,x,y,p\nnot an aedat4 file\n" * 50)
    elif kind == "empty folder":
        path.mkdir()
    elif kind == "truncated":
        path.write_bytes(davis346_path.read_bytes()[:2_000_000])
    overrides = ["data=recording", f"data.sequences=[{path},{path}]", "progress=false", "tensorboard=false"]
    from hydra import compose, initialize_config_dir

    from snn_cl.app import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    with pytest.raises(ConfigError, match=r"^config key data\.sequences\[0\]: .*" + path.name) as info:
        run(cfg, tmp_path / "run")
    assert "\n" not in str(info.value)
    assert not any((tmp_path / "run").glob("seed*"))  # no fold was started


def _cli(args, cwd, timeout=600):
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [sys.executable, "-m", "snn_cl", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize("launcher", [[], ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]])
def test_a_sweep_with_one_bad_point_starts_no_job(tmp_path, launcher):
    sweep = tmp_path / "sweep"
    proc = _cli(
        [
            "-m",
            *launcher,
            *QUICK,
            f"data.cache_dir={tmp_path / 'cache'}",
            "learner.lambda_u=0.2,5",
            f"hydra.sweep.dir={sweep}",
        ],
        tmp_path,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert lines == [
        "snn-cl-run: sweep job 1 of 2 (learner.lambda_u=5): config key learner.lambda_u: expected a finite "
        "number in [0.0, 1.0], got 5; no job was started"
    ]
    assert not sweep.exists()  # not even the sweep folder


# ------------------------------------------------------------------ the app: damaged run folders
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny run (two scenes, one fold) and its metrics."""
    from snn_cl.app import run

    root = tmp_path_factory.mktemp("finished")
    metrics = run(_cfg("checkpoint_every=20", cache=root / "cache"), root / "run")
    return root / "run", metrics, root / "cache"


def _copy_run(finished_run, tmp_path):
    import shutil

    source, metrics, cache = finished_run
    target = tmp_path / "run"
    shutil.copytree(source, target)
    return target, metrics, cache


def _scores(metrics):
    return [(r["snn_peak_f1"], r["density_peak_f1"]) for r in metrics["runs"]]


@pytest.mark.parametrize(
    "name,damage",
    [
        ("test.npz", "truncated"),
        ("test.npz", "empty"),
        ("test.npz", "CRC-flipped"),
        ("learn.json", "[1, 2]"),
        ("learn.json", "truncated"),
        ("checkpoint.pt", "random"),
        ("checkpoint.pt", "truncated"),
        ("checkpoint.pt", "{}"),
    ],
)
def test_a_damaged_fold_file_is_recomputed_with_a_notice_naming_it(finished_run, tmp_path, capsys, name, damage):
    from snn_cl._stored import write_torch_state
    from snn_cl.app import run

    run_dir, metrics, cache = _copy_run(finished_run, tmp_path)
    fold = run_dir / "seed0" / "fold0"
    if name == "checkpoint.pt":  # read only by a fold whose test did not finish (killed): as then
        (fold / "test.npz").unlink()
    path = fold / name
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "CRC-flipped":
        _flip_a_byte_of(path, "attention.npy")
    elif damage == "[1, 2]":
        path.write_text("[1, 2]")
    elif damage == "random":
        path.write_bytes(np.random.default_rng(1).bytes(4096))
    elif damage == "{}":
        write_torch_state(path, {}, {"fingerprint": "whatever"})
    capsys.readouterr()
    again = run(_cfg("checkpoint_every=20", cache=cache), run_dir)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert any(str(path) in line for line in err), err
    assert _scores(again) == _scores(metrics)  # recomputed: the same figures as the undamaged run


def test_another_configuration_in_the_same_folder_keeps_the_first_runs_results(finished_run, tmp_path, capsys):
    from snn_cl.app import run

    run_dir, metrics, cache = _copy_run(finished_run, tmp_path)
    first = {p.relative_to(run_dir): p.read_bytes() for p in run_dir.rglob("*") if p.is_file() and "tb" not in p.parts}
    other = run(_cfg("checkpoint_every=20", "learner.gamma=2", cache=cache), run_dir)
    err = capsys.readouterr().err
    assert "kept in" in err
    # every file of the first run is still there, byte for byte, in the folder or kept aside in it
    now = {}
    for p in run_dir.rglob("*"):
        if p.is_file():
            now.setdefault(p.name, []).append(p.read_bytes())
    lost = [str(rel) for rel, data in first.items() if rel.name != ".snn_cl.lock" and data not in now.get(rel.name, [])]
    assert lost == []
    assert json.loads((run_dir / "metrics.json").read_text())["config"]["learner"]["gamma"] == 2
    fresh = run(_cfg("checkpoint_every=20", "learner.gamma=2", cache=cache), tmp_path / "fresh")
    assert _scores(other) == _scores(fresh)


def test_a_second_process_in_a_busy_run_folder_is_refused_naming_the_first(finished_run, tmp_path):
    from snn_cl._locks import FolderBusyError
    from snn_cl.app import run

    run_dir, _, cache = _copy_run(finished_run, tmp_path)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from snn_cl._locks import FolderLock, LOCK_NAME; "
            f"lock = FolderLock({str(run_dir / '.snn_cl.lock')!r}).acquire(); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        stamp = (run_dir / "metrics.json").stat().st_mtime_ns
        with pytest.raises(
            FolderBusyError, match=rf"run folder {run_dir} is in use by another process: pid {holder.pid} on"
        ):
            run(_cfg("checkpoint_every=20", cache=cache), run_dir)
        assert (run_dir / "metrics.json").stat().st_mtime_ns == stamp
    finally:
        holder.kill()
        holder.wait()
    # killed (as by kill -9): the kernel released its lock, the folder is free at once
    run(_cfg("checkpoint_every=20", cache=cache), run_dir)


def test_a_full_disk_at_a_checkpoint_keeps_the_last_one_and_says_so_in_one_line(tmp_path, monkeypatch, one_thread):
    import errno

    from snn_cl import _stored
    from snn_cl._stored import load_torch_state
    from snn_cl.cli.run import os_error_line

    seq = _tiny_sequence()
    path = tmp_path / "checkpoint.pt"
    calls, real = [], _stored.write_torch_state

    def full_at_the_second(target, state, header):
        calls.append(target)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(target))
        return real(target, state, header)

    monkeypatch.setattr(_stored, "write_torch_state", full_at_the_second)
    with pytest.raises(OSError) as info:
        learn_sequence(
            ContinualDetector(**SMALL), seq, progress=False, checkpoint=path, checkpoint_every=10, fingerprint="fp"
        )
    assert os_error_line(info.value) == f"{path}: No space left on device"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]  # no temporary file left
    assert load_torch_state(path, fingerprint="fp")[0]["step"] == 10  # the last checkpoint, whole
    monkeypatch.setattr(_stored, "write_torch_state", real)  # space again: the rerun resumes from it
    resumed = learn_sequence(
        ContinualDetector(**SMALL), seq, progress=False, checkpoint=path, checkpoint_every=10, fingerprint="fp"
    )
    straight = learn_sequence(ContinualDetector(**SMALL), seq, progress=False)
    assert resumed.history == straight.history


def test_a_read_only_run_folder_is_refused_before_any_work(tmp_path, monkeypatch):
    import errno

    from snn_cl import _locks
    from snn_cl.app import run
    from snn_cl.cli.run import os_error_line

    def read_only(path, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(_locks, "open", read_only, raising=False)
    (tmp_path / "run").mkdir()
    with pytest.raises(OSError) as info:
        run(_cfg(cache=tmp_path / "cache"), tmp_path / "run")
    assert os_error_line(info.value) == f"{tmp_path / 'run' / '.snn_cl.lock'}: Read-only file system"
    assert list((tmp_path / "run").iterdir()) == []  # nothing built, learned or written


def test_a_run_killed_during_learning_resumes_to_the_uninterrupted_results(tmp_path, one_thread):
    """kill -9 while a learner writes its checkpoints: the rerun resumes from the last whole one and
    ends with the state, history and figures of a run never interrupted."""
    import signal
    import time

    path = tmp_path / "checkpoint.pt"
    script = (
        "import sys, torch; torch.set_num_threads(1)\n"
        "sys.path.insert(0, {tests!r})\n"
        "from test_reliability import SMALL, _tiny_sequence\n"
        "from snn_cl.learn import ContinualDetector, learn_sequence\n"
        "learn_sequence(ContinualDetector(**SMALL), _tiny_sequence(duration=2.0), progress=False, checkpoint={path!r},"
        " checkpoint_every=5, fingerprint='fp')\n"
    ).format(tests=str(Path(__file__).parent), path=str(path))
    child = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 120
    while not path.exists() and time.time() < deadline and child.poll() is None:
        time.sleep(0.01)
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert path.exists()
    seq = _tiny_sequence(duration=2.0)
    resumed_det = ContinualDetector(**SMALL)
    resumed = learn_sequence(resumed_det, seq, progress=False, checkpoint=path, checkpoint_every=5, fingerprint="fp")
    straight_det = ContinualDetector(**SMALL)
    straight = learn_sequence(straight_det, seq, progress=False)
    assert 0 < resumed.steps_this_run < resumed.steps == straight.steps
    assert resumed.history == straight.history and resumed.simulated_s == straight.simulated_s
    for key, value in straight_det.state_dict().items():
        assert torch.equal(value, resumed_det.state_dict()[key]), key


# ------------------------------------------------------------------------------ damaged caches
def _entry(cache: Path, seed: int = 0) -> Path:
    return next(p for p in cache.iterdir() if p.is_dir() and p.name.startswith(f"synthetic-s{seed}-"))


@pytest.fixture
def built_scene(tmp_path):
    from snn_cl.data.synthetic import load_synthetic_sequence

    cache = tmp_path / "cache"
    sequence = load_synthetic_sequence(0.3, 1, 0, cache_dir=cache, progress=False)
    return cache, sequence


def test_a_cached_sequence_rewritten_valid_but_different_is_built_again(built_scene, capsys):
    from snn_cl.data.synthetic import load_synthetic_sequence
    from snn_cl.events import write_events

    cache, sequence = built_scene
    entry = _entry(cache)
    write_events(entry / "events.npz", sequence.events[::2], sequence.sensor_size)  # valid, not what was built
    header = json.loads((entry / "sequence.json").read_text())
    header["n_events"] = int(sequence.events[::2].size)
    (entry / "sequence.json").write_text(json.dumps(header))
    capsys.readouterr()
    again = load_synthetic_sequence(0.3, 1, 0, cache_dir=cache, progress=False)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(entry / "events.npz") in err[0] and "building it again" in err[0]
    assert again.content_digest() == sequence.content_digest()


def test_a_truncated_cached_sequence_is_built_again_with_a_notice(built_scene, capsys):
    from snn_cl.data.synthetic import load_synthetic_sequence

    cache, sequence = built_scene
    events = _entry(cache) / "events.npz"
    events.write_bytes(events.read_bytes()[:1000])
    capsys.readouterr()
    again = load_synthetic_sequence(0.3, 1, 0, cache_dir=cache, progress=False)
    assert str(events) in capsys.readouterr().err
    assert again.content_digest() == sequence.content_digest()


def test_the_hidden_folder_of_a_killed_cache_write_is_removed(built_scene, capsys):
    import shutil

    from snn_cl.data.synthetic import load_synthetic_sequence

    cache, sequence = built_scene
    entry = _entry(cache)
    shutil.rmtree(entry)
    leftover = cache / f".{entry.name}.{2**22 - 3}.0123456789ab.tmp"  # a pid no process has
    leftover.mkdir()
    (leftover / "events.npz").write_bytes(b"half a file")
    live = cache / f".{entry.name}.{os.getpid()}.0123456789ab.tmp"  # a writer still alive: left alone
    live.mkdir()
    load_synthetic_sequence(0.3, 1, 0, cache_dir=cache, progress=False)
    assert not leftover.exists() and live.exists()
    assert str(leftover) in capsys.readouterr().err
