"""The project as a real package: the wheel carries the bundled YAML and runs from anywhere.

The slow test builds the wheel offline (``pip wheel --no-deps --no-build-isolation``, from a copy
of the source so the tree gets no ``build/``), installs it into a fresh virtual environment with
``--no-deps`` and borrows the dependencies from this environment through a ``.pth`` line (a plain
path line, so the editable install's own ``.pth`` files there are not processed and the source
tree stays invisible). From a scratch directory it then runs the installed ``uuv-autopilot``:
``sim`` with ``run`` against it, ``compare``, ``montecarlo`` and ``demo``, each at its smallest
size. Only loopback networking, free ports (port 0).

The fast tests check the package list in pyproject.toml against the tree and the lookup rules of
``autopilot.config.config_file`` (bundled YAML, or the folder of $UUV_AUTOPILOT_CONFIG).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from autopilot.config import (
    CONFIG_DIR_ENV,
    ConfigError,
    bundled_config_dir,
    config_dir,
    config_file,
    config_names,
)
from autopilot.vehicle.model import available_vehicles, load_vehicle

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("pyproject.toml", "README.md", "autopilot", "sim", "config")
BUNDLED = "autopilot._bundled_config"


# --------------------------------------------------------------------------------------------
# fast: the package list and the lookup rules


def _declared_packages() -> list[str]:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return list(data["tool"]["setuptools"]["packages"])


def test_pyproject_lists_every_package_of_the_tree() -> None:
    """Packages are listed in pyproject.toml (discovery cannot map config/ into autopilot), so a
    new subpackage that is not listed would silently miss from the wheel."""
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for top in ("autopilot", "sim") for p in (ROOT / top).rglob("__init__.py")
             if "__pycache__" not in p.parts}
    found |= {BUNDLED} | {f"{BUNDLED}.{d.name}" for d in (ROOT / "config").iterdir()
                          if d.is_dir() and any(d.glob("*.yaml"))}
    declared = _declared_packages()
    assert len(declared) == len(set(declared)), "a package is listed twice in pyproject.toml"
    assert not sorted(found - set(declared)), (
        f"add to [tool.setuptools] packages in pyproject.toml: {sorted(found - set(declared))}")
    assert not sorted(set(declared) - found), (
        f"listed in pyproject.toml but not in the tree: {sorted(set(declared) - found)}")


def test_bundled_config_is_the_repository_config_folder_in_this_install(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(CONFIG_DIR_ENV, raising=False)
    assert bundled_config_dir().resolve() == (ROOT / "config").resolve()
    assert config_dir() == bundled_config_dir()
    assert config_file("vehicles", "bluerov2.yaml").is_file()
    assert config_file("service.yaml").is_file()
    assert "paper_straight" in config_names("paths")


def test_the_override_folder_replaces_the_bundled_one(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "vehicles").mkdir()
    shutil.copy(bundled_config_dir() / "vehicles" / "bluerov2.yaml", tmp_path / "vehicles" / "mine.yaml")
    monkeypatch.setenv(CONFIG_DIR_ENV, str(tmp_path))
    assert config_file("vehicles", "mine.yaml") == tmp_path / "vehicles" / "mine.yaml"
    assert available_vehicles() == ["mine"]
    assert load_vehicle("mine").mass > 0
    with pytest.raises(ConfigError) as err:
        load_vehicle("bluerov2")
    assert str(tmp_path / "vehicles" / "bluerov2.yaml") in str(err.value)
    assert "no such vehicle" in str(err.value)


# --------------------------------------------------------------------------------------------
# slow: build, install, run


def _run(cmd: list[str], *, timeout: float = 60.0, **kw: object) -> subprocess.CompletedProcess[str]:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL,
                          **kw)  # type: ignore[call-overload]
    print(f"{time.monotonic() - t0:5.1f} s  {Path(cmd[0]).name} {' '.join(cmd[1:4])}")  # seen with -s
    return proc


def _check(proc: subprocess.CompletedProcess[str], what: str) -> str:
    assert proc.returncode == 0, (f"{what}: exit {proc.returncode}\n--- stdout\n{proc.stdout[-3000:]}"
                                  f"\n--- stderr\n{proc.stderr[-3000:]}")
    return proc.stdout


def _setuptools_can_build() -> str | None:
    """Why this environment cannot build the wheel offline, or None."""
    try:
        version = importlib.metadata.version("setuptools")
    except importlib.metadata.PackageNotFoundError:
        return "setuptools is not installed"
    if int(version.split(".")[0]) < 77:
        return f"setuptools {version} < 77 (build-system requires)"
    return None


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    """The wheel built from this tree, installed without dependencies into a fresh venv."""
    problem = _setuptools_can_build()
    if problem:
        pytest.fail(f"cannot build the wheel offline: {problem}; run .venv/bin/pip install -e '.[dev]'")
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=ignore)
        else:
            shutil.copy2(ROOT / name, src / name)
    wheels = base / "wheels"
    _check(_run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                 "--no-index", "--wheel-dir", str(wheels), str(src)], timeout=120), "pip wheel")
    (wheel,) = wheels.glob("uuv_autopilot-*.whl")

    venv = base / "venv"
    _check(_run([sys.executable, "-m", "venv", "--without-pip", str(venv)]), "venv")
    py = venv / "bin" / "python"
    # Install before the .pth exists: pip then sees only the fresh venv and never this one's
    # editable install of the project.
    _check(_run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps",
                 "--no-index", str(wheel)], timeout=120), "pip install")
    site = Path(_check(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]),
                       "sysconfig").strip())
    dev_paths = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "_uuv_dev_dependencies.pth").write_text("".join(f"{p}\n" for p in dev_paths))

    work = base / "work"  # not the repository: nothing of the source tree is importable from here
    work.mkdir()
    yield {"venv": venv, "python": py, "script": venv / "bin" / "uuv-autopilot", "site": site,
           "work": work, "wheel": wheel}


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in (CONFIG_DIR_ENV, "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    # The installed wheel flies its kernels as plain Python: the fallback of a platform without
    # numba (autopilot/jit.py), in a real service and SITL; and no compile of the new install.
    env["UUV_AUTOPILOT_JIT"] = "0"
    return env


_PROBE = """
import json, os, sys
import autopilot, sim
from autopilot.config import bundled_config_dir, config_file
from autopilot.control.registry import default_gains_path
from autopilot.estimation.estimator import load_estimator_config
from autopilot.guidance.library import available_paths, load_path
from autopilot.service.config import load_service_config
from autopilot.vehicle.model import available_vehicles, load_vehicle
from autopilot import jit
cfg = load_service_config()
load_estimator_config(); load_path("paper_straight"); load_vehicle("bluerov2")
print(json.dumps({
    "autopilot": autopilot.__file__, "sim": sim.__file__, "bundled": str(bundled_config_dir()),
    "service": str(config_file("service.yaml")), "gains": str(default_gains_path()),
    "vehicles": available_vehicles(), "paths": available_paths(), "controller": cfg.controller,
    "sys_path": sys.path, "jit": jit.ENABLED,
}))
"""


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_installed_wheel_runs_from_anywhere_with_its_bundled_config(installed: dict[str, Path]) -> None:
    venv, work, exe = installed["venv"].resolve(), installed["work"], str(installed["script"])
    env = _env()

    def inside_venv(path: str) -> bool:
        return Path(path).resolve().is_relative_to(venv)

    # The YAML is in the wheel, next to the code.
    import zipfile
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    for f in ("service.yaml", "controller.yaml", "vehicles/bluerov2.yaml", "paths/paper_straight.yaml"):
        assert f"autopilot/_bundled_config/{f}" in names, f"{f} is not in the wheel"

    # The installed package and its bundled config load, from inside the fresh venv only.
    probe = json.loads(_check(_run([str(installed["python"]), "-c", _PROBE], cwd=work, env=env), "probe"))
    for key in ("autopilot", "sim", "bundled", "service", "gains"):
        assert inside_venv(probe[key]), f"{key} comes from {probe[key]}, not the installed wheel"
    assert not any(Path(p).resolve() == ROOT.resolve() for p in probe["sys_path"] if p)
    assert {"bluerov2", "paper_uuv"} <= set(probe["vehicles"])
    assert {"paper_straight", "paper_circle"} <= set(probe["paths"])
    assert probe["jit"] is False  # the plain-Python kernels (UUV_AUTOPILOT_JIT=0, _env)

    for cmd in ("sim", "run"):
        assert "usage:" in _check(_run([exe, cmd, "--help"], cwd=work, env=env), f"{cmd} --help")

    # The SITL vehicle on a free loopback port, and the service against it for 2 s, its service
    # YAML given with --config (relative names inside it resolve to the bundled files).
    user_cfg = work / "user"
    user_cfg.mkdir()
    shutil.copy(probe["service"], user_cfg / "service.yaml")
    sitl = subprocess.Popen([exe, "sim", "--listen", "127.0.0.1:0", "--vehicle", "bluerov2"], cwd=work,
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert sitl.stdout is not None
        ready, _, _ = select.select([sitl.stdout], [], [], 30.0)
        line = sitl.stdout.readline() if ready else ""
        match = re.search(r"listening on udp 127\.0\.0\.1:(\d+)", line)
        assert match, f"the SITL vehicle did not report its port: {line!r}"
        port = int(match.group(1))
        service = _run([exe, "run", "--config", str(user_cfg / "service.yaml"),
                        "--vehicle-address", f"127.0.0.1:{port}", "--no-telemetry", "--record", "",
                        "--duration", "2"], cwd=work, env=env, timeout=60)
        _check(service, "run")
    finally:
        if sitl.poll() is None:
            sitl.send_signal(signal.SIGINT)
        try:
            _, sitl_err = sitl.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            sitl.kill()
            _, sitl_err = sitl.communicate(timeout=5)
    assert sitl.returncode == 0, f"sim: exit {sitl.returncode}\n{sitl_err[-3000:]}"
    packets = re.search(r"(\d+) packets", sitl_err)
    assert packets and int(packets.group(1)) > 0, f"the SITL vehicle heard nothing:\n{sitl_err[-3000:]}"

    # The offline studies and the end-to-end demo at their smallest.
    out = _check(_run([exe, "compare", "--duration", "2", "--no-progress", "straight/BB+BSMC"],
                      cwd=work, env=env), "compare")
    assert "straight/BB+BSMC" in out
    out = _check(_run([exe, "montecarlo", "--vehicles", "1", "--duration", "2", "--paths", "straight",
                       "--laws", "BB+BSMC", "--no-progress"], cwd=work, env=env), "montecarlo")
    assert "BB+BSMC" in out
    _check(_run([exe, "demo", "--paths", "straight", "--duration", "3", "--speed", "5",
                 "--bound", "1e9", "--out", str(work / "demo")], cwd=work, env=env, timeout=120), "demo")
    assert (work / "demo" / "demo.json").is_file()
