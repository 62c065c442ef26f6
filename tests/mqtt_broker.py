"""A real MQTT broker for the VDA 5050 tests: Debian's mosquitto on 127.0.0.1 with a free port.

The test writes the broker's config file (loopback listener only, no persistence, anonymous or
with a password file); ``.ci/run`` installs mosquitto when it is missing. VDA 5050 JSON Schemas
are read from ../shared/vda5050/2.1.0 (or ../../shared for a worktree); tests that need them skip
with the reason when neither exists.
"""

from __future__ import annotations

import getpass
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Optional

import pytest

from agv_runtime.devtools.loopback import free_port, wait_port

REPO = Path(__file__).resolve().parents[1]


def mosquitto_binary() -> Optional[str]:
    return shutil.which("mosquitto") or next((p for p in ("/usr/sbin/mosquitto", "/usr/bin/mosquitto")
                                              if os.path.exists(p)), None)


class Broker:
    """``Broker(tmp_path).start()``: mosquitto on 127.0.0.1:``port``; ``stop()`` / ``kill()``."""

    def __init__(self, directory: Path, users: Optional[dict[str, str]] = None, port: Optional[int] = None):
        self.dir = Path(directory)
        self.users = users
        self.port = port or free_port()
        self.host = "127.0.0.1"
        self.proc: Optional[subprocess.Popen] = None

    def start(self) -> Broker:
        exe = mosquitto_binary()
        if exe is None:
            pytest.skip("mosquitto is not installed (apt-get install -y mosquitto; .ci/run does it)")
        self.dir.mkdir(parents=True, exist_ok=True)
        # Started as root, mosquitto would switch to the user "mosquitto", which cannot read the
        # test's private temporary folder (the password file): stay who we are.
        lines = [f"listener {self.port} 127.0.0.1", "persistence false", "log_dest stderr",
                 "log_type error", "log_type warning", f"user {getpass.getuser()}"]
        if self.users:
            pw = self.dir / "passwd"
            pw.write_text("")
            for user, password in self.users.items():
                subprocess.run(["mosquitto_passwd", "-b", str(pw), user, password], check=True,
                               capture_output=True)
            lines += ["allow_anonymous false", f"password_file {pw}"]
        else:
            lines.append("allow_anonymous true")
        conf = self.dir / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        self.proc = subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if not wait_port(self.port, 10.0):
            err = self.proc.stderr.read().decode(errors="replace") if self.proc.poll() is not None else ""
            self.stop()
            raise RuntimeError(f"mosquitto did not listen on 127.0.0.1:{self.port}: {err.strip()[:300]}")
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"


def schema_dir() -> Optional[Path]:
    env = os.environ.get("VDA5050_SCHEMA_DIR")
    cands = ([Path(env)] if env else []) + [REPO.parent / "shared" / "vda5050" / "2.1.0",
                                            REPO.parent.parent / "shared" / "vda5050" / "2.1.0"]
    return next((p for p in cands if (p / "state.schema").is_file()), None)


class Schemas:
    """jsonschema (draft 2020-12) validators of the six VDA 5050 2.1.0 topics, with date-time format checks."""

    def __init__(self, directory: Path):
        import jsonschema

        self.validators = {}
        checker = jsonschema.Draft202012Validator.FORMAT_CHECKER
        for name in ("order", "instantActions", "state", "visualization", "connection", "factsheet"):
            schema = json.loads((directory / f"{name}.schema").read_text())
            self.validators[name] = jsonschema.Draft202012Validator(schema, format_checker=checker)

    def errors(self, topic_name: str, body: dict) -> list[str]:
        import re

        v = self.validators[topic_name]
        out = [f"{topic_name}: {'/'.join(map(str, e.absolute_path))}: {e.message}" for e in v.iter_errors(body)]
        ts = body.get("timestamp")
        if ts is not None and not re.match(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z$", ts):
            out.append(f"{topic_name}: timestamp {ts!r} is not ISO 8601 UTC (YYYY-MM-DDTHH:mm:ss.ffZ)")
        return out

    def check(self, topic_name: str, body: dict) -> None:
        errs = self.errors(topic_name, body)
        assert not errs, "\n".join(errs[:10])


def require_schemas() -> Schemas:
    d = schema_dir()
    if d is None:
        pytest.skip("the VDA 5050 2.1.0 JSON Schemas are not at ../shared/vda5050/2.1.0 (set VDA5050_SCHEMA_DIR)")
    return Schemas(d)


def wait_until(pred, timeout: float, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())
