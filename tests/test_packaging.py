"""The package as a user installs it: the packages and configs a wheel ships, dependency ranges and the
tested pins, extras with one-line messages, the version, the help texts and the small inference file.

The wheel itself is built, installed in a clean venv and run from another folder by ``.ci/run``."""

from __future__ import annotations

import argparse
import importlib
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
import torch

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package (the dev extra)
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _python(code: str, *args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300, cwd=cwd or ROOT
    )


# ------------------------------------------------------------------ what the wheel ships
def test_the_listed_packages_are_the_packages_on_disk():
    setuptools = PYPROJECT["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "snn_cl").rglob("__init__.py")}
    on_disk |= {"snn_cl.nn.csrc"}  # the C++ sources, a data-only package
    on_disk |= {"snn_cl.configs"} | {f"snn_cl.configs.{p.name}" for p in (ROOT / "configs").iterdir() if p.is_dir()}
    assert listed == on_disk
    assert setuptools["package-dir"] == {"snn_cl.configs": "configs"}
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    assert all(data.get(name) == ["*.yaml"] for name in listed if name.startswith("snn_cl.configs"))


def test_the_configs_are_package_data_found_by_importlib_resources():
    import importlib.resources

    from snn_cl.app import CONFIG_DIR

    assert CONFIG_DIR == Path(str(importlib.resources.files("snn_cl.configs")))
    assert (CONFIG_DIR / "config.yaml").is_file()
    groups = {p.name for p in CONFIG_DIR.iterdir() if p.is_dir() and any(p.glob("*.yaml"))}
    assert {"data", "model", "learner", "oracle", "eval", "baseline", "experiment", "lambdas"} <= groups


# ------------------------------------------------------------------ dependencies
def _name(requirement: str) -> str:
    return re.match(r"[A-Za-z0-9_.\-]+", requirement)[0].lower().replace("_", "-")


def test_the_library_depends_on_ranges_and_constraints_pin_the_tested_set():
    requirements = list(PYPROJECT["project"]["dependencies"])
    for extra in PYPROJECT["project"]["optional-dependencies"].values():
        requirements += [r for r in extra if not r.startswith("snn-cl")]
    assert not [r for r in requirements if "==" in r], "pins belong in constraints.txt"
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            pins.setdefault(_name(line), []).append(line)
    assert {_name(r) for r in requirements} <= set(pins)
    assert 'torch==2.14.1; platform_machine == "x86_64"' in pins["torch"]
    assert 'torchvision==0.29.1; platform_machine == "x86_64"' in pins["torchvision"]
    # the installed versions are the pinned ones (this venv was made with -c constraints.txt)
    for name in ("numpy", "scipy", "scikit-learn", "hydra-core", "tonic"):
        assert f"{name}=={version(name)}" in [p.split(";")[0] for p in pins[name]]


def test_the_core_imports_without_the_optional_packages():
    """``pip install snn-cl`` alone: the torch modules, event I/O, binning, the datasets and scoring work
    with every package of the extras missing."""
    code = """
import sys
for name in ("cv2", "hydra", "omegaconf", "matplotlib", "tensorboard", "PIL", "yaml", "evlib", "tonic"):
    sys.modules[name] = None
import numpy as np, torch
from snn_cl import ContinualDetector
from snn_cl.events import SensorSize, bin_events, downsample_events, make_events, read_recording, write_events
from snn_cl.data import Sequence
from snn_cl.eval import detect, pr_curve, mean_interval
from snn_cl.learn import learn_sequence, test_sequence, save_inference, load_inference
events = make_events(np.arange(0, 20000, 10), np.arange(2000) % 40, np.arange(2000) % 30, np.arange(2000) % 2)
spikes = bin_events(events, SensorSize(40, 30), 5000)
det = ContinualDetector(height=30, width=40, kernel_size=10, stride=5, n_kernels=4, readout_kernel=3)
for s in spikes:
    attention = det.step(s)
print("core ok", tuple(attention.shape))
"""
    done = _python(code)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "core ok" in done.stdout


@pytest.mark.parametrize(
    ("blocked", "statement", "extra"),
    [
        ("cv2", "import snn_cl.events.emulator", "oracles"),
        ("cv2", "from snn_cl.data import make_synthetic_sequence; make_synthetic_sequence", "oracles"),
        ("matplotlib", "from snn_cl.eval import plot_pr_curves", "app"),
        ("omegaconf", "import snn_cl.app", "app"),
    ],
)
def test_an_optional_part_without_its_extra_fails_with_one_line_naming_it(tmp_path, blocked, statement, extra):
    aedat2 = tmp_path / "old.aedat"
    aedat2.write_bytes(b"#!AER-DAT2.0\r\n" + bytes(16))
    code = f"import sys\nsys.modules[{blocked!r}] = None\n{statement}\n"
    done = _python(code, str(aedat2))
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.endswith(f"pip install 'snn-cl[{extra}]'"), done.stderr[-2000:]
    assert last.startswith("snn_cl._optional.MissingDependency: ")


def test_the_main_job_without_the_app_extra_ends_with_one_line():
    code = (
        "import sys\nsys.modules['hydra'] = None\nsys.argv = ['snn-cl-run']\nfrom snn_cl.cli.run import main\nmain()\n"
    )
    done = _python(code)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "snn-cl-run: the main job needs hydra-core, which is not installed: pip install 'snn-cl[app]'"
    ]


# ------------------------------------------------------------------ version, names, help
def test_the_version_comes_from_the_package_metadata_and_both_commands_print_it():
    import snn_cl

    assert snn_cl.__version__ == version("snn-cl") == PYPROJECT["project"]["version"]
    for module in ("snn_cl.cli", "snn_cl"):
        done = subprocess.run(
            [sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=120, cwd=ROOT
        )
        assert done.returncode == 0, done.stderr
        program = "snn-cl" if module == "snn_cl.cli" else "snn-cl-run"
        assert done.stdout.startswith(f"{program} {snn_cl.__version__} (torch {torch.__version__.split('+')[0]}")


def test_dir_lists_the_public_names_before_they_are_imported():
    code = """
import snn_cl, snn_cl.events, snn_cl.data, snn_cl.learn, snn_cl.labels, snn_cl.eval
public = [n for n in dir(snn_cl) if not n.startswith("_")]
print(public)
assert public == sorted(["ContinualDetector", "LearnerConfig", "baselines", "data", "eval", "events", "labels", "learn", "nn"])
assert "__version__" in dir(snn_cl)
for package in (snn_cl.events, snn_cl.data, snn_cl.learn, snn_cl.labels, snn_cl.eval):
    names = [n for n in dir(package) if not n.startswith("_")]
    assert set(package.__all__) <= set(names), (package, set(package.__all__) - set(names))
    for name in package.__all__:
        getattr(package, name)
assert "read_recording" in dir(snn_cl.events) and "plot_pr_curves" in dir(snn_cl.eval)
"""
    done = _python(code)
    assert done.returncode == 0, done.stderr[-3000:]


def test_the_main_jobs_help_leads_with_its_groups_and_hides_the_schemas():
    done = subprocess.run(
        [sys.executable, "-m", "snn_cl", "--help"], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-2000:]
    text = done.stdout
    assert text.startswith("snn-cl-run: the main job of snn_cl.")
    assert "powered by Hydra" not in text and "schema" not in text
    groups = text.split("Config groups")[1].split("Run settings")[0]
    assert "  data: recording, synthetic, synthetic_paper, vtest_drone*," in groups
    assert "  oracle: ground_truth, hog, ssdlite, yolov3_tiny*" in groups
    # every group says what it is (its options' line, then a description line)
    lines = groups.splitlines()
    undescribed = [
        line for k, line in enumerate(lines) if re.match(r"  \w+: ", line) and not lines[k + 1].startswith("      ")
    ]
    assert undescribed == []
    settings = text.split("Run settings")[1].split("Flags (Hydra's")[0]
    assert "  seeds=[0]\n      learner seeds" in settings and "  tensorboard=true\n      TensorBoard" in settings
    # the flags: a help each, and --version is ours (Hydra's own list would say "Show Hydra's version")
    flags = text.split("Flags (Hydra's")[1].split("Examples:")[0]
    assert "Hydra's version" not in flags and "  --version                the package's version" in flags
    assert all(len(line.split("  ", 2)[-1].strip()) > 5 for line in flags.splitlines()[1:] if line.strip())


def test_snn_cl_help_describes_the_tools_and_every_flag_of_every_command_has_help(monkeypatch):
    done = subprocess.run([sys.executable, "-m", "snn_cl.cli", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0
    assert "snn_cl's tools for event-camera data" in done.stdout and "examples:" in done.stdout
    from snn_cl import cli

    parsers = []

    class Parsed(Exception):
        pass

    def capture(self, args=None, namespace=None):
        parsers.append(self)
        raise Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    for module in ["snn_cl.cli", *(f"snn_cl.cli.{m}" for m, _ in cli.DELEGATED.values())]:
        main = importlib.import_module(module).main
        with pytest.raises(Parsed):
            main([])
    assert len(parsers) == 1 + len(cli.DELEGATED)

    def actions(parser):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for choice in action._choices_actions:
                    yield parser.prog, choice
                continue
            yield parser.prog, action

    missing = [(prog, a.dest) for p in parsers for prog, a in actions(p) if not a.help]
    assert missing == []


# ------------------------------------------------------------------ summaries a person reads
def _metrics(seeds, folds):
    one = {"mean": 0.5, "ci_low": None, "ci_high": None, "sd": None, "n": len(seeds), "confidence": 0.95}
    return {
        "seeds": seeds,
        "folds": [{"learn_sequence": i, "test_sequence": i + 1, "snn": one, "density": one} for i in range(folds)],
        "summary": {"snn": one, "density": one, "difference": one},
        "plots": {"pr": "pr.png", "montages": []},
    }


def test_the_summary_of_one_seed_and_one_fold_says_what_it_is():
    from snn_cl.app import summary_lines

    lines = summary_lines(_metrics([0], 1))
    assert lines[0] == (
        "peak F1 (seed 0; one seed gives no interval, seeds=10 for means with intervals); "
        "the reference: event density, no learning"
    )
    assert lines[2].startswith("the fold's PR curve: SNN 0.500")
    assert not any(line.endswith("no interval:") or "3-fold" in line for line in lines)
    assert summary_lines(_metrics([0, 1, 2], 3))[4].startswith("3-fold averaged PR curve: SNN")


# ------------------------------------------------------------------ the inference file
def test_the_inference_file_is_small_loads_safely_and_gives_the_same_maps(tmp_path):
    from snn_cl import ContinualDetector
    from snn_cl.learn import load_inference, save_inference

    detector = ContinualDetector()  # the paper's sizes: 514 KB of parameters
    generator = torch.Generator().manual_seed(0)
    spikes = torch.rand((12, 2, 130, 173), generator=generator) < 0.05
    label = detector.label_from_boxes([[60, 30, 90, 110]])
    for k, s in enumerate(spikes[:6]):
        detector.step(s, label if k == 0 else None)
    path = save_inference(detector, tmp_path / "inference.pt")
    torch.save(detector.checkpoint_state(), tmp_path / "checkpoint.pt")
    size, resume_size = path.stat().st_size, (tmp_path / "checkpoint.pt").stat().st_size
    assert size < 1.1 * detector.parameter_bytes() and resume_size > 20 * size
    loaded = load_inference(path)
    assert not loaded.training and not loaded.has_learning_state
    reference = detector.export_inference()
    for s in spikes[6:]:
        assert torch.equal(loaded.step(s), reference.step(s))
    with pytest.raises(ValueError, match=r"checkpoint\.pt: expected an inference file .*resume checkpoint"):
        load_inference(tmp_path / "checkpoint.pt")


def test_readme_commands_install_with_the_constraints_as_ci_does():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    main_job = "python3 -m venv .venv && .venv/bin/pip install -c constraints.txt -e '.[app]' && .venv/bin/snn-cl-run"
    tests = "python3 -m venv .venv && .venv/bin/pip install -c constraints.txt -e '.[dev]' && .venv/bin/python -m pytest -q -ra"
    assert main_job in readme and tests in readme
    assert tests.replace("pip install", "pip install -q") in ci
    assert "bash .ci/wheel-smoke" in ci
    requires = PYPROJECT["project"]["requires-python"]
    assert requires == ">=3.10" and "(Python 3.10 or later; tested on 3.11)" in readme
