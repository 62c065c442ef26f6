"""The README's proof that the package works installed, with no checkout: build the wheel, a
fresh venv in another directory, `pip install` the wheel, then `agv sim --fast`, `agv plan` on a
shipped map, `agv run` on the shipped sim.yaml against the mock LMS111 and a mock drive (both
from the installed package, on 127.0.0.1), `agv replay` of the log it wrote, and `agv run` on
the shipped robot.yaml failing with one line (its /etc/agv map is not there). Every command runs
with the working directory outside the checkout and PYTHONPATH cleared.

Dependencies (and setuptools for the build) come from a wheelhouse kept between runs
(``$AGV_TEST_WHEELHOUSE``, default ~/.cache/agv-runtime/test-wheelhouse), filled by ``pip wheel``
from the package index on the first run; later runs build and install offline from it
(``--no-index``), without byte-compiling (``--no-compile``), which keeps the test near a minute
plus the commands themselves.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WHEELHOUSE = Path(os.environ.get("AGV_TEST_WHEELHOUSE", Path.home() / ".cache" / "agv-runtime" / "test-wheelhouse"))
IGNORE = shutil.ignore_patterns(".git", ".venv", ".ci", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
                                ".hypothesis", "logs", "sim-out", "out")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)
    return False


class Installed:
    """A venv with the built wheel installed; ``run(*argv)`` runs a command from its bin/."""

    def __init__(self, root: Path):
        self.root = root
        self.venv = root / "venv"
        self.bin = self.venv / "bin"
        self.cwd = root / "work"
        self.cwd.mkdir()
        self.env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        self.env["PATH"] = f"{self.bin}{os.pathsep}{self.env.get('PATH', '')}"

    def run(self, *argv: str, timeout: float = 300, check: bool = True) -> subprocess.CompletedProcess:
        exe = argv[0] if os.path.isabs(argv[0]) else str(self.bin / argv[0])
        out = subprocess.run([exe, *argv[1:]], cwd=self.cwd, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check:
            assert out.returncode == 0, f"{' '.join(argv)}: exit {out.returncode}\n{out.stderr[-3000:]}"
        return out

    def spawn(self, *argv: str) -> subprocess.Popen:
        return subprocess.Popen([str(self.bin / argv[0]), *argv[1:]], cwd=self.cwd, env=self.env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _pip(*args: str, cwd: Path, check: bool = True, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", *args], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=timeout)
    assert not check or out.returncode == 0, f"pip {' '.join(args)}: exit {out.returncode}\n{out.stderr[-3000:]}"
    return out


def _fill_wheelhouse(wheel: Path, cwd: Path) -> None:
    """The wheel's dependencies and the build requirements, as wheels, from the package index."""
    WHEELHOUSE.mkdir(parents=True, exist_ok=True)
    _pip("wheel", "-q", "-w", str(WHEELHOUSE), str(wheel), "setuptools>=68", "wheel", cwd=cwd)
    for own in WHEELHOUSE.glob("agv_runtime-*.whl"):  # only the dependencies are kept
        own.unlink()


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    root = tmp_path_factory.mktemp("installed")
    src, dist = root / "src", root / "dist"
    shutil.copytree(REPO, src, symlinks=True, ignore=IGNORE)  # a clean copy: the build never writes into the checkout
    offline = ["--no-index", "--find-links", str(WHEELHOUSE)]
    build = ["wheel", str(src), "-w", str(dist), "--no-deps", "-q"]
    if _pip(*build, *offline, cwd=root, check=False).returncode != 0:  # build isolation, setuptools from the index
        _pip(*build, cwd=root)
        WHEELHOUSE.mkdir(parents=True, exist_ok=True)
        _pip("wheel", "-q", "-w", str(WHEELHOUSE), "setuptools>=68", "wheel", cwd=root)
    wheel = next(dist.glob("agv_runtime-*.whl"))
    # A fresh venv; pip (>= 22.3) installs into it from outside (--python), which spares the
    # venv its own copy of pip: the install is the same.
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root / "venv")], check=True, cwd=root, timeout=120)
    inst = Installed(root)
    install = ["--python", str(inst.bin / "python"), "install", "-q", "--no-compile", *offline, str(wheel)]
    if _pip(*install, cwd=inst.cwd, check=False).returncode != 0:  # first run, or new dependencies
        _fill_wheelhouse(wheel, root)
        _pip(*install, cwd=inst.cwd)
    return inst


def test_the_wheel_holds_one_import_root_and_the_shipped_files(installed):
    out = installed.run("python", "-c", "import agv_runtime, importlib.util as u; print(agv_runtime.__file__); "
                        "print(u.find_spec('drivers'), u.find_spec('tools'))")
    where, clashes = out.stdout.splitlines()
    assert Path(where).is_relative_to(installed.venv) and not Path(where).is_relative_to(REPO)
    assert clashes == "None None"  # no top-level `drivers` / `tools` packages
    listed = installed.run("agv", "config", "list").stdout.split()
    for name in ("robot.yaml", "sim.yaml", "maps/warehouse.yaml", "scenarios/demo.yaml", "scenarios/maps/hall.yaml",
                 "zenoh/robot-lan.json5", "zenoh/mtls-acl.json5", "systemd/agv-runtime.service"):
        assert name in listed
    robot = Path(installed.run("agv", "config", "path", "robot.yaml").stdout.strip())
    assert robot.is_file() and robot.is_relative_to(installed.venv)
    typed = installed.run("python", "-c", "import agv_runtime.shipped as s, pathlib; "
                          "print((pathlib.Path(s.__file__).parent / 'py.typed').is_file())")
    assert typed.stdout.strip() == "True"
    # A field engineer's copy of the merged config loads back to the same config anywhere.
    etc = installed.root / "etc-agv"
    etc.mkdir()
    shown = installed.run("agv", "config", "show", "robot.yaml", "--set", "map.file=/etc/agv/maps/floor.yaml").stdout
    (etc / "robot.yaml").write_text(shown)
    again = installed.run("agv", "config", "show", str(etc / "robot.yaml")).stdout
    assert shown.splitlines()[2:] == again.splitlines()[2:]
    bad = installed.run("agv", "config", "path", "nope.yaml", check=False)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "nope.yaml" in bad.stderr


def test_sim_fast_and_plan_on_a_shipped_map(installed):
    sim = installed.run("agv", "sim", "--fast", "--json", timeout=600)
    summary = json.loads(sim.stdout.strip().splitlines()[-1])
    assert summary["reached"] is True and summary["collision"] is False
    warehouse = installed.run("agv", "config", "path", "maps/warehouse.yaml").stdout.strip()
    plan = installed.run("agv", "plan", "--map", warehouse, "--start", "2,7.8", "--goal", "56,24", "--json")
    assert len(json.loads(plan.stdout)["key_points"]) >= 2


def test_run_on_the_shipped_configs(installed):
    # robot.yaml names /etc/agv/maps/floor.yaml, which is not on this machine: one line, exit 2.
    robot = installed.run("agv", "run", "--config", installed.run("agv", "config", "path", "robot.yaml").stdout.strip(),
                          "--seconds", "3", check=False)
    assert robot.returncode == 2 and "map.file" in robot.stderr and len(robot.stderr.strip().splitlines()) == 1
    # sim.yaml against the mock LMS111 and a mock drive behind python-can-remote, all installed.
    lidar_port, can_port, zenoh_port = _free_port(), _free_port(), _free_port()
    procs = [installed.spawn("agv", "mock-lidar", "--port", str(lidar_port)),
             installed.spawn("python", "-m", "can_remote", "-i", "virtual", "-c", f"inst-{uuid.uuid4().hex[:6]}",
                             "-H", "127.0.0.1", "-p", str(can_port))]
    try:
        assert _wait_port(lidar_port, 60) and _wait_port(can_port, 60), "the mocks did not listen"
        url = f"ws://127.0.0.1:{can_port}/"
        drive = installed.spawn("agv", "mock-drive", "--interface", "remote", "--channel", url, "--seconds", "120")
        procs.append(drive)
        assert "ready" in drive.stdout.readline()
        logs = installed.root / "logs"
        sim_yaml = installed.run("agv", "config", "path", "sim.yaml").stdout.strip()
        run = installed.run("agv", "run", "--config", sim_yaml, "--set", f"lidar.port={lidar_port}",
                            "--set", "can.interface=remote", "--set", f"can.channel={url}",
                            "--set", f"telemetry.zenoh.listen=[tcp/127.0.0.1:{zenoh_port}]", "--set", f"recorder.dir={logs}",
                            "--set", "mission.goal=[6.0, 8.0]", "--seconds", "3", timeout=180)
        assert "devices up" in run.stderr and "Traceback" not in run.stderr
        mcaps = sorted(logs.glob("*.mcap"))
        assert len(mcaps) == 1
        replay = installed.run("agv", "replay", str(mcaps[0]), "--json", timeout=300)
        assert json.loads(replay.stdout)["match"] is True
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
