"""A plain (non-editable) install ships the assets and task definitions inside the package and installs
no generic top-level names: built as a wheel, installed into an empty folder, imported from elsewhere."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from mjarl import suite

REPO = Path(__file__).resolve().parent.parent


def source_packages() -> set[str]:
    """Every package of the source tree: mjarl/'s folders with an __init__.py, and the mapped folders."""
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "mjarl").rglob("__init__.py")}
    return found | {"mjarl.assets", "mjarl.tasks", "mjarl.viz"}


def test_the_packages_list_names_every_package():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert source_packages() - listed == set(), "pyproject.toml's packages miss these: a plain install lacks them"
    assert listed - source_packages() == set(), "pyproject.toml lists packages that do not exist"


@pytest.mark.slow
def test_wheel_install_finds_assets_and_tasks(tmp_path):
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(REPO), "-w", str(wheels)],
        check=True,
        cwd=tmp_path,
    )
    wheel = next(wheels.glob("mjarl-*.whl"))
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        cwd=tmp_path,
    )
    top_level = sorted(p.name for p in target.iterdir() if not p.name.endswith(".dist-info"))
    assert top_level in (["bin", "mjarl"], ["mjarl"]), top_level
    script = (
        "import mjarl, mjarl.sim.resources as r, gymnasium as gym\n"
        "from mjarl import suite\n"
        "print(mjarl.__file__)\n"
        "print(r.highway_xml())\n"
        "env = suite.load('highway', 'attack_17_30', task_kwargs={'random': 0}); env.reset()\n"
        "print(len(suite.ALL_TASKS), env.step([0.0]).observation['t_h'][0])\n"
        "gym.make('mjarl/highway-follow_scripted-v0').reset(seed=0)\n"
        "import importlib, pkgutil\n"  # every module of the installed copy imports (no package left out)
        "[importlib.import_module(m.name) for m in pkgutil.walk_packages(mjarl.__path__, 'mjarl.')\n"
        " if not m.name.endswith('__main__')]\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script],
        check=True,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"},
    ).stdout.split("\n")
    assert out[0].startswith(str(target)), f"imported {out[0]}, not the installed copy"
    assert out[1] == str(target / "mjarl" / "assets" / "highway.xml")
    assert out[2].split()[0] == str(len(suite.ALL_TASKS)), "every task definition was installed"
