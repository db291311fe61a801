"""The built wheel works outside the checkout: configs, scenarios and missions ship inside it.

Builds the wheel (``pip wheel --no-deps``), installs it into a fresh virtual environment and,
from an empty directory, runs ``sitl-plant sim step --json``, ``autopilot fly step
--dry-run`` and ``autopilot demo``.

Cost: a fresh venv that downloads every dependency from the package index takes ~70 s on
this machine before anything runs, so the venv is made ``--without-pip`` and gets the
*dependencies* (numpy, pymavlink, mavsdk, ...) from the test environment's site-packages
through a ``.pth`` path entry. That entry adds the directory to ``sys.path`` only: the
``.pth`` files in it -- among them the editable install of this project -- are not run, so
``autopilot`` and ``sitl_plant`` can come only from the wheel, which the test checks.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest
from conftest import REPO

pytestmark = [pytest.mark.slow, pytest.mark.e2e]

#: what a wheel build never needs (environments, caches, build output, logs)
_NOT_SOURCE = (".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
               ".ruff_cache", ".hypothesis", "autopilot-demo", "logs", "out")  # fmt: skip


def _env(venv_dir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AUTOPILOT_CONFIG_DIR")}
    env["PATH"] = f"{venv_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(venv_dir)
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv dir, empty working dir, wheel path) with the wheel installed."""
    root = tmp_path_factory.mktemp("wheel")
    dist = root / "dist"
    # build from a clean copy: an in-tree build/ directory can carry stale modules along
    src = root / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*_NOT_SOURCE))
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = dist.glob("smcnn_autopilot-*.whl")
    vdir = root / "venv"
    venv.EnvBuilder(with_pip=False).create(vdir)
    vpy = vdir / "bin" / "python"
    site = subprocess.run(
        [str(vpy), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    deps = sysconfig.get_paths()["purelib"]  # this environment's: dependencies only
    Path(site, "_test_dependencies.pth").write_text(deps + "\n")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(vpy), "install", "--no-deps", "-q",
         "--no-index", str(whl)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    work = root / "empty"
    work.mkdir()
    return vdir, work, whl


def test_the_wheel_ships_the_yaml(installed):
    _, _, whl = installed
    names = set(zipfile.ZipFile(whl).namelist())
    for rel in Path(REPO, "config").rglob("*.yaml"):
        assert f"autopilot/data/{rel.relative_to(REPO / 'config').as_posix()}" in names, rel
    assert not any(n.startswith(("config/", "tests/")) for n in names)


def test_package_and_data_come_from_the_wheel(installed):
    vdir, work, _ = installed
    code = (
        "import autopilot, sitl_plant, json; from autopilot.config import repo_config_dir;"
        "print(json.dumps([autopilot.__file__, sitl_plant.__file__, str(repo_config_dir())]))"
    )
    r = subprocess.run(
        [str(vdir / "bin" / "python"), "-c", code],
        cwd=work, env=_env(vdir), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    for p in json.loads(r.stdout):
        assert Path(p).resolve().is_relative_to(vdir.resolve()), p
        assert not Path(p).resolve().is_relative_to(REPO.resolve()), p


def test_sim_and_dry_run_by_name_from_an_empty_directory(installed):
    vdir, work, _ = installed
    env = _env(vdir)
    r = subprocess.run(
        [str(vdir / "bin" / "sitl-plant"), "sim", "step", "--json"],
        cwd=work, env=env, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stderr == ""  # --json and no terminal: no progress line, nothing else
    sim = json.loads(r.stdout)
    assert sim["scenario"] == "step" and sim["status"] == "ok"
    assert sim["metrics"]["z"]["sse_m"] < 0.05
    r = subprocess.run(
        [str(vdir / "bin" / "autopilot"), "fly", "step", "--dry-run", "--json"],
        cwd=work, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    plan = json.loads(r.stdout)
    assert plan["mission"] and plan["mission_duration_s"] > 10
    # a path is a path: a missing one is an error that names the packaged missions
    r = subprocess.run(
        [str(vdir / "bin" / "autopilot"), "fly", "config/missions/step.yaml", "--dry-run"],
        cwd=work, env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and "step" in r.stderr and "no such file" in r.stderr
    assert list(work.iterdir()) == []


def test_demo_from_an_empty_directory(installed):
    vdir, work, _ = installed
    r = subprocess.run(
        [str(vdir / "bin" / "autopilot"), "demo", "--json", "--log", "demo"],
        cwd=work, env=_env(vdir), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert out["flight_exit_code"] == 0 and out["mavlink_loop"] and out["in_process"]
    assert (work / "demo" / "summary.json").exists() and (work / "demo" / "flight.tlog").exists()
