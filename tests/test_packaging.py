"""An installed copy (`pip install .` in a fresh venv) finds its configs, flies as the repository.

The wheel is built from a copy of the sources (offline: setuptools and wheel are test
dependencies) and installed without its dependencies into a fresh venv that sees this
venv's packages for those (a `.pth` line), so the test needs no network and installs
nothing twice. The runs go from a folder far from the repository, so nothing of the
checkout can stand in for what the wheel ships. Cost: a wheel and a venv (about 10 s),
numba compiling the installed copy's physics once (3-4 s), and one short scenario flown by
each copy.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(400)
# Wall-clock or path figures: they differ between any two runs.
NOT_COMPARED = {"wall_time_s", "realtime_factor", "startup_wall_s", "tlog", "truth_csv",
                "control_overruns", "estimator_counters"}  # fmt: skip


def test_every_package_folder_is_in_pyprojects_list() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    folders = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("autopilot", "sitl", "drivers", "harness")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert folders - listed == set(), "add the new package to pyproject.toml's packages"
    mapped = config["tool"]["setuptools"]["package-dir"]
    folders_of_configs = {p.parent for p in (ROOT / "configs").rglob("*.toml")}
    assert {Path(ROOT / folder) for folder in mapped.values()} == folders_of_configs


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel installed; its python."""
    base = tmp_path_factory.mktemp("packaging")
    source = base / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in ("autopilot", "sitl", "drivers", "harness", "configs"):
        shutil.copytree(ROOT / folder, source / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))  # fmt: skip
    wheels = base / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
         "--quiet", "--wheel-dir", str(wheels), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = wheels.glob("jetpilot-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)  # fmt: skip
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout.strip()
    # The dependencies (and pip) from this venv, after the fresh venv's own site-packages.
    (Path(purelib) / "jetpilot-test-deps.pth").write_text(
        sysconfig.get_paths()["purelib"] + "\n", encoding="utf-8"
    )
    install = subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr[-2000:]
    return python


def where_from(python: Path, module: str, cwd: Path) -> Path:
    code = f"import {module}; print({module}.__file__)"
    found = subprocess.run([str(python), "-c", code], cwd=cwd, capture_output=True, text=True,
                           check=True, timeout=60)  # fmt: skip
    return Path(found.stdout.strip())


def fly(python: Path, scenario: str, work: Path, cwd: Path) -> dict[str, Any]:
    proc = subprocess.run(
        [str(python), "-m", "sitl.scenario", scenario, "--json", "--work-dir", str(work)],
        cwd=cwd, capture_output=True, text=True, timeout=300,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    result: dict[str, Any] = json.loads(proc.stdout)
    result["stderr"] = proc.stderr
    result["outputs"] = "".join(p.read_text(encoding="utf-8") for p in work.glob("*.out"))
    return result


@pytest.fixture(scope="module")
def installed_run(installed: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """two_legs.toml flown by the installed copy, named by itself, far from the checkout."""
    base = tmp_path_factory.mktemp("installed_run")
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    sitl_file = where_from(installed, "sitl", elsewhere)
    run = fly(installed, "two_legs.toml", base / "run", elsewhere)
    run["sitl_file"] = sitl_file
    return run


def test_the_installed_copy_ships_its_configs_and_runs_from_them(
    installed_run: dict[str, Any],
) -> None:
    sitl_file = installed_run["sitl_file"]
    assert ROOT not in sitl_file.parents  # the wheel's copy, not the checkout
    configs = sitl_file.parents[1] / "drivers" / "configs"
    shipped = sorted(p.relative_to(configs).as_posix() for p in configs.rglob("*.toml"))
    in_repo = sorted(p.relative_to(ROOT / "configs").as_posix()
                     for p in (ROOT / "configs").rglob("*.toml"))  # fmt: skip
    assert shipped == in_repo
    # A scenario named by itself is the shipped one; the simulator reads the shipped boat.
    scenario = configs / "scenarios" / "two_legs.toml"
    assert f"the shipped scenario {scenario}" in installed_run["stderr"]
    assert installed_run["mission_complete"] is True
    outputs = installed_run["outputs"]
    assert "sitl: warning" not in outputs  # no built-in defaults stood in
    assert "autopilot: warning" not in outputs


def test_the_installed_copy_flies_as_the_repository(
    installed_run: dict[str, Any], tmp_path: Path
) -> None:
    scenario = str(ROOT / "configs" / "scenarios" / "two_legs.toml")
    repository = fly(Path(sys.executable), scenario, tmp_path / "repository", ROOT)
    for key in set(repository) - NOT_COMPARED - {"stderr", "outputs"}:
        assert installed_run[key] == repository[key], key


def test_the_installed_copys_sweeps_find_their_scenarios_in_the_package(
    installed: Path, tmp_path: Path
) -> None:
    """A shipped sweep names `configs/scenarios/...` (and `configs/boats/...`): in an
    installed copy that is the package's drivers/configs/ (harness/sweep.py), wherever the
    command runs."""
    code = (
        "import pathlib, drivers.defaults as d\n"
        "from harness.sweep import load_sweep\n"
        "from harness.jobs import expand\n"
        "for p in sorted((d.INSTALLED_CONFIGS / 'sweeps').glob('*.toml')):\n"
        "    s = load_sweep(p)\n"
        "    boat = s.boat.relative_to(d.INSTALLED_CONFIGS) if s.boat else None\n"
        "    scenario = s.scenarios[0][1].relative_to(d.INSTALLED_CONFIGS)\n"
        "    print(p.name, len(expand(s)), scenario, boat)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([str(installed), "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.splitlines() == [
        "heading_gains.toml 96 scenarios/square.toml None",
        "robustness.toml 144 scenarios/square.toml None",
        "tuned_heavy.toml 36 scenarios/heading_step.toml boats/heavy.toml",
        "tuned_light.toml 36 scenarios/heading_step.toml boats/light.toml",
    ]
