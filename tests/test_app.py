"""The main job: the protocol's outputs, resume, config errors before any work, sweeps and their collector."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from snn_cl.app import CONFIG_DIR, ConfigError, run, summary_lines

QUICK = [
    "data=synthetic",
    "data.duration_s=0.5",
    "progress=false",
    "log_every=10",
    "image_every=50",
    "checkpoint_every=40",
]


def _cfg(*overrides):
    # in-process runs load their two tiny sequences lazily unless a test asks for worker processes
    lazy = [] if any(o.startswith("prepare_workers=") for o in overrides) else ["prepare_workers=1"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[*QUICK, *lazy, *overrides])


def test_the_paper_preset_is_the_papers():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["preset=paper"])
    assert cfg.data.kind == "vtest_drone" and [list(f) for f in cfg.data.folds] == [[0, 1], [1, 2], [2, 0]]
    assert cfg.oracle.name == "yolov3-tiny"
    assert (cfg.learner.lambda_u, cfg.learner.lambda_s, cfg.learner.gamma, cfg.learner.theta_th) == (0.2, 0.8, 0.5, 0.2)
    assert cfg.learner.lr == 5e-6 and cfg.eval.eps == 5.0 and cfg.eval.min_samples == 2
    assert (cfg.model.kernel_size, cfg.model.stride, cfg.model.n_kernels, cfg.model.readout_kernel) == (30, 5, 64, 12)
    assert _cfg().oracle.name == "ground-truth"  # synthetic data learns from its exact boxes


def test_protocol_writes_every_seed_with_intervals_and_a_rerun_reuses_finished_folds(tmp_path):
    metrics = run(_cfg("seeds=[3,5]"), tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["seeds"] == [3, 5] and on_disk["config"]["data"]["kind"] == "synthetic"
    assert [(r["seed"], r["fold"]) for r in on_disk["runs"]] == [(3, 0), (5, 0)]
    # one fold: each seed's 3-fold figure is its fold's peak; the summary is their mean and t-interval
    per_seed = [r["snn_peak_f1"] for r in on_disk["per_seed"]]
    assert per_seed == [r["snn_peak_f1"] for r in on_disk["runs"]]
    from scipy import stats

    mean, half = np.mean(per_seed), stats.t.ppf(0.975, 1) * np.std(per_seed, ddof=1) / np.sqrt(2)
    snn = on_disk["summary"]["snn"]
    assert snn["mean"] == pytest.approx(mean) and on_disk["snn_peak_f1"] == pytest.approx(mean)
    assert (snn["ci_low"], snn["ci_high"]) == pytest.approx((mean - half, mean + half))
    ref = [r["density_peak_f1"] for r in on_disk["per_seed"]]
    assert ref[0] == ref[1]  # the reference learns nothing: the same for every seed
    diff = on_disk["summary"]["difference"]
    assert diff["mean"] == pytest.approx(mean - ref[0]) and diff["ci_high"] - diff["ci_low"] == pytest.approx(2 * half)
    assert on_disk["folds"][0]["snn"]["mean"] == pytest.approx(mean)
    # the two seeds are two learners: different initial Phi, different maps
    a, b = (np.load(tmp_path / f"seed{s}" / "fold0" / "test.npz")["attention"] for s in (3, 5))
    assert not np.array_equal(a, b)
    for seed in (3, 5):
        fold = tmp_path / f"seed{seed}" / "fold0"
        for name in ("checkpoint.pt", "test.npz", "learn.json", "pr.png", "montage.png"):
            assert (fold / name).stat().st_size > 0, name
    assert (tmp_path / "pr.png").stat().st_size > 0 and any((tmp_path / "tb").iterdir())
    lines = summary_lines(on_disk)
    assert "mean of 2 seeds" in lines[0] and "fold 0: learn 0 -> test 1" in lines[1]
    assert f"SNN {mean:.3f} [{mean - half:.3f}, {mean + half:.3f}]" in lines[2]
    stamp = (tmp_path / "seed3" / "fold0" / "test.npz").stat().st_mtime_ns
    again = run(_cfg("seeds=[3,5]"), tmp_path)
    assert (tmp_path / "seed3" / "fold0" / "test.npz").stat().st_mtime_ns == stamp  # not rerun
    assert again["summary"] == metrics["summary"]


def test_seeds_as_a_count_and_bad_seeds_are_refused():
    from snn_cl.learn.protocol import seed_list

    assert seed_list(3) == [0, 1, 2] and seed_list([4, 1]) == [4, 1]
    for bad in (0, -1, True, [], [1, 1], [0, -2], ["a"]):
        with pytest.raises(ValueError, match="seeds"):
            seed_list(bad)


@pytest.mark.parametrize(
    "override,key",
    [
        ("learner.lambda_u=1.5", "learner.lambda_u"),
        ("learner.lambda_s=-0.1", "learner.lambda_s"),
        ("learner.lr=-1", "learner.lr"),
        ("learner.label_rule=nearest", "learner.label_rule"),
        ("learner.scaler_momentum=1.5", "learner.scaler_momentum"),
        ("model.lif.tau_mem=-0.07", "model.lif.tau_mem"),
        ("model.kernel_size=200", "model.kernel_size"),
        ("model.fused=maybe", "model.fused"),
        ("oracle.name=yolov9", "oracle.name"),
        ("eval.eps=0", "eval.eps"),
        ("eval.min_samples=0", "eval.min_samples"),
        ("eval.n_thresholds=1", "eval.n_thresholds"),
        ("eval.match_method=nearest", "eval.match_method"),
        ("data.folds=[[0,5]]", "data.folds"),
        ("data.dt_us=0", "data.dt_us"),
        ("learner.readout_every=sometimes", "learner.readout_every"),
        ("prepare_workers=0", "prepare_workers"),
        ("seeds=[1,1]", "seeds"),
        ("seeds=0", "seeds"),
        ("max_steps=-5", "max_steps"),
    ],
)
def test_a_bad_config_value_is_refused_before_any_work_naming_its_key(tmp_path, override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        run(_cfg(override), tmp_path / "run")
    assert not (tmp_path / "run").exists()  # nothing was built or written


def test_every_config_key_is_checked_against_one_constraint_table():
    from dataclasses import fields

    from omegaconf import OmegaConf

    from snn_cl.app import APP_CONSTRAINTS, LEARNER_KEYS
    from snn_cl.eval import EVAL_CONSTRAINTS, EvalSettings
    from snn_cl.learn import LearnerConfig
    from snn_cl.learn.detector import LEARNER_CONSTRAINTS

    def keys(node, prefix):
        out = []
        for k, v in node.items():
            out += keys(v, f"{prefix}.{k}") if OmegaConf.is_dict(v) else [f"{prefix}.{k}"]
        return out

    cfg = _cfg()
    # every model and learner key of the YAML is a LearnerConfig field, checked by the library's table,
    # but model.person_size, the app's rule that sets three of them (checked by its own constraint)
    model_keys = set(keys(cfg.model, "model")) - {"model.person_size"}
    assert model_keys | set(keys(cfg.learner, "learner")) == set(LEARNER_KEYS)
    assert "model.person_size" in APP_CONSTRAINTS
    assert set(LEARNER_CONSTRAINTS) == {f.name for f in fields(LearnerConfig)}
    assert set(LEARNER_KEYS.values()) <= set(LEARNER_CONSTRAINTS)
    assert set(EVAL_CONSTRAINTS) == {f.name for f in fields(EvalSettings)}
    assert set(keys(cfg.eval, "eval")) <= set(APP_CONSTRAINTS)
    top = {k for k in cfg if not OmegaConf.is_dict(cfg[k])} - {"train_data"}  # a section, null by default
    assert top <= set(APP_CONSTRAINTS)
    # given, the CNN's training set from elsewhere is a data and an oracle section, checked as the run's are
    elsewhere = keys(_cfg("train_data=synthetic_paper").train_data, "train_data")
    assert {k.removeprefix("train_data.") for k in elsewhere} == set(keys(cfg.data, "data")) | set(
        keys(cfg.oracle, "oracle")
    )
    checked = {k for k in APP_CONSTRAINTS if k.startswith(("data.", "oracle."))}
    assert {k.removeprefix("train_data.") for k in APP_CONSTRAINTS if k.startswith("train_data.")} == checked


def test_a_tuning_split_with_the_wrong_number_of_trajectories_is_refused(tmp_path):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["data=vtest_drone_tune", "data.trajectory_seeds=[100,101]"])
    with pytest.raises(ConfigError, match=r"data\.trajectory_seeds: expected one seed per entry"):
        run(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_the_command_line_refuses_a_bad_value_in_one_line_with_exit_status_2(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "snn_cl", "learner.lambda_u=2", f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "snn-cl-run: config key learner.lambda_u: expected a finite number in [0.0, 1.0], got 2"
    ]
    assert "Traceback" not in proc.stdout + proc.stderr
    # Hydra's own record of the call is all there is: nothing was built, learned or scored
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [".hydra", "app.log"]


def test_min_samples_above_2_is_scored_by_scikit_learn_through_the_app(tmp_path):
    metrics = run(_cfg("eval.min_samples=3", "tensorboard=false"), tmp_path)
    from snn_cl.eval import pr_curve
    from snn_cl.learn.protocol import load_test

    result = load_test(tmp_path / "seed0" / "fold0" / "test.npz")
    curve = pr_curve(list(result.density), result.boxes, min_samples=3, method="sklearn")
    assert metrics["runs"][0]["density_curve"]["tp"] == curve.tp.tolist()


def test_sequences_prepared_in_worker_processes_equal_the_lazily_loaded_ones():
    from snn_cl.app import prepare_sequences, sequence_loaders

    cfg = _cfg("prepare_workers=2")
    lazy = sequence_loaders(cfg)
    prepared = prepare_sequences(cfg, sequence_loaders(cfg))
    assert sorted(prepared) == sorted(lazy) == [0, 1]
    for key in lazy:
        a, b = lazy[key](), prepared[key]()
        assert a.name == b.name and a.events.size > 0
        assert np.array_equal(a.events, b.events)
        assert len(a.oracle_boxes) == len(b.oracle_boxes)
        assert all(np.array_equal(x, y) for x, y in zip(a.oracle_boxes, b.oracle_boxes))
    assert prepare_sequences(_cfg(), lazy) is lazy  # prepare_workers=1: the lazy loaders themselves


def test_synthetic_scenes_are_rendered_once_into_data_cache_dir(tmp_path, monkeypatch):
    from snn_cl.app import sequence_loaders
    from snn_cl.data import synthetic

    cfg = _cfg("data.duration_s=0.2", f"data.cache_dir={tmp_path}")
    first = sequence_loaders(cfg)[0]()
    names = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))  # (hidden: entry locks)
    assert names[0] == "labels" and names[1].startswith("synthetic-s0-p2-d0.2-") and len(names) == 2
    assert any((tmp_path / "labels").iterdir())  # the oracle's boxes beside them

    def no_render(*args, **kwargs):
        raise AssertionError("rendered again")

    monkeypatch.setattr(synthetic, "make_synthetic_sequence", no_render)
    again = sequence_loaders(cfg)[0]()
    assert again.content_digest() == first.content_digest()


def _snn_cl_run(args, cwd, timeout=900):
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "snn_cl", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_joblib_multirun_and_the_collector_pooling_seeds(tmp_path):
    sweep = tmp_path / "sweep"
    _snn_cl_run(
        [
            "-m",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
            f"hydra.sweep.dir={sweep}",
            *QUICK,
            "tensorboard=false",
            "learner.gamma=0,2",
            "seeds=[0],[1,2]",
        ],
        tmp_path,
    )
    assert sorted(p.name for p in sweep.iterdir() if (p / "metrics.json").exists()) == ["0", "1", "2", "3"]
    from snn_cl.eval.collect import collect_sweep
    from snn_cl.eval.stats import mean_interval, paired_difference

    paths = collect_sweep(sweep)
    rows = {r["overrides"]: r for r in paths["rows"]}
    assert sorted(rows) == ["learner.gamma=0", "learner.gamma=2"]
    for name, row in rows.items():
        # the run of seed 0 and the run of seeds 1 and 2 pool into one configuration of three seeds
        assert row["seeds"] == [0, 1, 2] and len(row["runs"]) == 2
        per_seed = {}
        for run_dir in row["runs"]:
            metrics = json.loads((sweep / run_dir / "metrics.json").read_text())
            per_seed.update({r["seed"]: r for r in metrics["per_seed"]})
        snn = [per_seed[s]["snn_peak_f1"] for s in (0, 1, 2)]
        ref = [per_seed[s]["density_peak_f1"] for s in (0, 1, 2)]
        assert row["snn"] == mean_interval(snn).as_dict()
        assert row["difference"] == paired_difference(snn, ref).as_dict()
    table = paths["csv"].read_text().splitlines()
    assert table[0].startswith("overrides,seeds,snn_mean,snn_ci_low,snn_ci_high,density_mean") and len(table) == 3
    # one row per configuration in each of the two tables (3-fold curve; the folds' own curves)
    averaged, per_fold = paths["markdown"].read_text().split("Each fold's own curve")
    assert averaged.count("learner.gamma=") == 2 and per_fold.count("learner.gamma=") == 2
    assert paths["plot"].stat().st_size > 0 and "differences_plot" not in paths
    # a paired comparison with a baseline configuration, over the seeds both ran, drawn seed by seed
    with_baseline = collect_sweep(sweep, baseline="learner.gamma=0")
    assert with_baseline["differences_plot"] == sweep / "sweep_vs_baseline.png"
    compared = {r["overrides"]: r for r in with_baseline["rows"]}
    a = compared["learner.gamma=2"]["_per_seed_snn"]
    b = compared["learner.gamma=0"]["_per_seed_snn"]
    expected = paired_difference([a[s] for s in (0, 1, 2)], [b[s] for s in (0, 1, 2)]).as_dict()
    assert compared["learner.gamma=2"]["snn_minus_baseline"] == {**expected, "seeds": [0, 1, 2]}
    with pytest.raises(ValueError, match="baseline 'learner.gamma=1' is none of the configurations"):
        collect_sweep(sweep, plot=False, baseline="learner.gamma=1")


def test_collector_refuses_a_seed_held_by_two_runs_of_one_configuration(tmp_path):
    metrics = run(_cfg("tensorboard=false"), tmp_path / "0")
    (tmp_path / "1").mkdir()
    (tmp_path / "1" / "metrics.json").write_text(json.dumps(metrics, default=float))
    from snn_cl.eval.collect import collect_sweep

    with pytest.raises(ValueError, match="seed 0 of the configuration defaults is in two runs"):
        collect_sweep(tmp_path)


@pytest.mark.slow
def test_submitit_local_executor_runs_one_job(tmp_path):
    sweep = tmp_path / "sweep"
    _snn_cl_run(
        [
            "-m",
            "hydra/launcher=submitit_local",
            "hydra.launcher.timeout_min=15",
            f"hydra.sweep.dir={sweep}",
            *QUICK,
            "tensorboard=false",
            "learner.lambda_u=0.2",
        ],
        tmp_path,
    )
    metrics = json.loads((sweep / "0" / "metrics.json").read_text())
    assert metrics["config"]["learner"]["lambda_u"] == 0.2
    assert (sweep / ".submitit").is_dir()  # the job went through submitit's executor


def test_collector_pools_runs_whose_overrides_differ_only_in_order_or_spelling(tmp_path):
    metrics = run(_cfg("tensorboard=false"), tmp_path / "0")
    for name, seed, overrides in (
        ("0", 0, ["- threads=1", "- learner.gamma=2", "- learner.freeze_phi=true", "- learner.lr=2.25e-5"]),
        ("1", 1, ["- learner.lr=2.25e-05", "- learner.freeze_phi=True", "- learner.gamma=2", "- threads=1"]),
        ("2", 0, ["- learner.lr=1e-5", "- learner.freeze_phi=True", "- learner.gamma=2", "- threads=1"]),
    ):
        stored = json.loads(json.dumps(metrics, default=float))
        for row in stored["per_seed"] + stored["runs"]:
            row["seed"] = seed
        (tmp_path / name / ".hydra").mkdir(parents=True, exist_ok=True)
        (tmp_path / name / ".hydra" / "overrides.yaml").write_text("\n".join([*overrides, f"- seeds=[{seed}]"]) + "\n")
        (tmp_path / name / "metrics.json").write_text(json.dumps(stored))
    from snn_cl.eval.collect import collect_sweep

    rows = {r["overrides"]: r for r in collect_sweep(tmp_path, plot=False)["rows"]}
    # Hydra reads each value: true/True and 2.25e-5/2.25e-05 are one setting, written as stored settings are
    assert sorted(rows) == ["learner.lr=1e-05", "learner.lr=2.25e-05"]
    assert rows["learner.lr=2.25e-05"]["seeds"] == [0, 1] and rows["learner.lr=1e-05"]["seeds"] == [0]
    assert "learner.freeze_phi=True" in rows["learner.lr=1e-05"]["_common"]


def test_collector_pairs_each_folds_own_peak_with_the_baseline(tmp_path):
    # a candidate that raises every fold's own peak while its folds peak at other thresholds: the
    # second table shows the per-fold gains and what the averaged curve's one threshold costs
    metrics = run(_cfg("tensorboard=false"), tmp_path / "src")
    n_folds = len(metrics["folds"])
    rng = np.random.default_rng(0)
    peaks = {}
    for name, setting in (("0", "learner.gamma=0.5"), ("1", "learner.gamma=2")):
        for seed in (0, 1, 2):
            folds = rng.uniform(0.2, 0.6, n_folds).round(4).tolist()
            averaged = round(float(np.mean(folds)) - rng.uniform(0.0, 0.1), 4)
            peaks[setting, seed] = (folds, averaged)
        stored = json.loads(json.dumps(metrics, default=float))
        stored["per_seed"] = [
            {
                **stored["per_seed"][0],
                "seed": s,
                "snn_peak_f1_per_fold": peaks[setting, s][0],
                "snn_peak_f1": peaks[setting, s][1],
            }
            for s in (0, 1, 2)
        ]
        stored["runs"] = [{**r, "seed": s} for s in (0, 1, 2) for r in stored["runs"] if r["seed"] == 0]
        (tmp_path / name / ".hydra").mkdir(parents=True)
        (tmp_path / name / ".hydra" / "overrides.yaml").write_text(f"- {setting}\n- seeds=[0,1,2]\n")
        (tmp_path / name / "metrics.json").write_text(json.dumps(stored))
    from snn_cl.eval.collect import collect_sweep
    from snn_cl.eval.stats import mean_interval, paired_difference

    paths = collect_sweep(tmp_path, plot=False, baseline="learner.gamma=0.5")
    rows = {r["overrides"]: r for r in paths["rows"]}
    mine = {s: peaks["learner.gamma=2", s] for s in (0, 1, 2)}
    theirs = {s: peaks["learner.gamma=0.5", s] for s in (0, 1, 2)}
    row = rows["learner.gamma=2"]
    assert row["fold_mean"] == mean_interval([np.mean(mine[s][0]) for s in (0, 1, 2)]).as_dict()
    cost = paired_difference([np.mean(mine[s][0]) for s in (0, 1, 2)], [mine[s][1] for s in (0, 1, 2)])
    assert row["averaging_cost"] == cost.as_dict() and cost.mean > 0
    for i in range(n_folds):
        expected = paired_difference([mine[s][0][i] for s in (0, 1, 2)], [theirs[s][0][i] for s in (0, 1, 2)])
        assert row["folds_minus_baseline"][i] == expected.as_dict()
    expected = paired_difference([np.mean(mine[s][0]) for s in (0, 1, 2)], [np.mean(theirs[s][0]) for s in (0, 1, 2)])
    assert row["fold_mean_minus_baseline"] == expected.as_dict()
    text = paths["markdown"].read_text()
    table = text[text.index("Each fold's own curve") :].splitlines()
    assert table[2].split(" | ")[-1] == "fold_mean_minus_baseline |"
    line = next(t for t in table if t.startswith("| learner.gamma=2 |"))
    assert f"{expected.mean:.4f} [{expected.low:.4f}, {expected.high:.4f}]" in line
    # the strongest no-learning reference beside every configuration, paired on the seeds
    strong = [r["reference_peak_f1"] for r in json.loads((tmp_path / "1" / "metrics.json").read_text())["per_seed"]]
    minus = paired_difference([mine[s][1] for s in (0, 1, 2)], strong)
    assert row["minus_reference"] == minus.as_dict() and row["reference"]["spec"] == metrics["reference"]
    assert "snn_minus_reference" in text and f"({metrics['reference']})" in text


def test_collector_refuses_a_folder_without_runs(tmp_path):
    from snn_cl.eval.collect import collect_sweep

    with pytest.raises(ValueError, match="no run folder"):
        collect_sweep(tmp_path)


def test_collector_by_stored_settings_pools_runs_launched_with_other_overrides(tmp_path):
    # an experiment's default point and the default's own seeds: other launch overrides, one configuration
    from snn_cl.config import result_configuration
    from snn_cl.eval.collect import collect_sweep

    metrics = json.loads(json.dumps(run(_cfg("tensorboard=false"), tmp_path / "src"), default=float))

    def stored(name, seed, overrides, gamma=None, drop_refine=False, cnn_epochs=None):
        m = json.loads(json.dumps(metrics))
        for row in m["per_seed"] + m["runs"]:
            row["seed"] = seed
        if gamma is not None:
            m["config"]["learner"]["gamma"] = gamma
        if drop_refine:  # a run written before eval.refine existed
            del m["config"]["eval"]["refine"]
        if cnn_epochs is not None:  # an SNN run's unused CNN settings do not count
            m["config"]["baseline"]["epochs"] = cnn_epochs
        (tmp_path / "sweep" / name / ".hydra").mkdir(parents=True)
        (tmp_path / "sweep" / name / ".hydra" / "overrides.yaml").write_text(
            "".join(f"- {o}\n" for o in [*overrides, f"seeds=[{seed}]"])
        )
        (tmp_path / "sweep" / name / "metrics.json").write_text(json.dumps(m))

    stored("0", 0, ["threads=1"], cnn_epochs=3)
    stored("1", 1, ["+experiment=gamma", "learner.gamma=0.5"], gamma=0.5, drop_refine=True)
    stored("2", 0, ["+experiment=gamma", "learner.gamma=2"], gamma=2.0)
    rows = {
        r["overrides"]: r
        for r in collect_sweep(tmp_path / "sweep", plot=False, configuration=result_configuration)["rows"]
    }
    assert sorted(rows) == ["learner.gamma=0.5", "learner.gamma=2.0"]
    assert rows["learner.gamma=0.5"]["seeds"] == [0, 1] and rows["learner.gamma=2.0"]["seeds"] == [0]
    assert (
        "eval.refine=none" in rows["learner.gamma=0.5"]["_common"]
        and "detector=snn" in rows["learner.gamma=0.5"]["_common"]
    )
    # by launch overrides the same runs are three configurations
    assert len(collect_sweep(tmp_path / "sweep", plot=False)["rows"]) == 3
    # a baseline named by a setting it holds (shared ones included), paired over the shared seed
    compared = collect_sweep(tmp_path / "sweep", plot=False, baseline="learner.gamma=0.5 detector=snn",
                             configuration=result_configuration)["rows"]  # fmt: skip
    assert {r["overrides"]: r["snn_minus_baseline"]["seeds"] for r in compared}["learner.gamma=2.0"] == [0]
    with pytest.raises(ValueError, match="more than one"):
        collect_sweep(tmp_path / "sweep", plot=False, baseline="detector=snn", configuration=result_configuration)
