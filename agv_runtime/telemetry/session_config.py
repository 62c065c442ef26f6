"""Build the Zenoh session config from `telemetry.zenoh` (see config/zenoh/ for full examples)."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

from agv_runtime.config import ConfigError
from agv_runtime.config.sections.telemetry import ZenohSessionConfig

_KEY = "telemetry.zenoh"


def _resolve(base_dir: Path, p: str) -> str:
    path = Path(p)
    return str(path if path.is_absolute() else (base_dir / path))


def session_config(zcfg: ZenohSessionConfig, base_dir: Path = Path(".")) -> zenoh.Config:
    """A ``zenoh.Config``: the JSON5 file named by ``config_file`` as it is, or one built from
    the keys (mode, endpoints, scouting off unless enabled, lease, TLS). Relative paths are
    resolved against ``base_dir`` (the config file's folder). Bad values raise ConfigError."""
    if zcfg.config_file is not None:
        path = _resolve(base_dir, zcfg.config_file)
        if not Path(path).is_file():
            raise ConfigError(f"{_KEY}.config_file", f"no such Zenoh config file: {path}")
        from agv_runtime.textfile import TextFileError, read_text

        try:  # Zenoh's own message for a binary file names a Rust source line
            read_text(path, "Zenoh config file")
        except TextFileError as exc:
            raise ConfigError(f"{_KEY}.config_file", f"{path}: {exc}") from None
        try:
            return zenoh.Config.from_file(path)
        except Exception as exc:  # zenoh.ZError: parse errors, unknown keys
            raise ConfigError(f"{_KEY}.config_file", f"{path}: {exc}") from None
    c = zenoh.Config()
    items: list[tuple[str, object]] = [
        ("mode", zcfg.mode),
        ("listen/endpoints", list(zcfg.listen)),
        ("connect/endpoints", list(zcfg.connect)),
        ("scouting/multicast/enabled", zcfg.multicast_scouting),
        ("scouting/gossip/enabled", zcfg.gossip),
        ("transport/link/tx/lease", zcfg.lease_ms),
    ]
    tls = zcfg.tls
    if tls.root_ca_certificate is not None:
        items.append(("transport/link/tls/root_ca_certificate", _resolve(base_dir, tls.root_ca_certificate)))
    if tls.certificate is not None:
        cert, key = _resolve(base_dir, tls.certificate), _resolve(base_dir, tls.private_key or "")
        items += [("transport/link/tls/listen_certificate", cert), ("transport/link/tls/listen_private_key", key),
                  ("transport/link/tls/connect_certificate", cert), ("transport/link/tls/connect_private_key", key)]
    if tls.enable_mtls:
        items.append(("transport/link/tls/enable_mtls", True))
    items.append(("transport/link/tls/verify_name_on_connect", tls.verify_name_on_connect))
    for key, value in items:
        try:
            c.insert_json5(key, json.dumps(value))
        except Exception as exc:
            name = {"listen/endpoints": "listen", "connect/endpoints": "connect"}.get(key, key)
            raise ConfigError(f"{_KEY}.{name}", f"Zenoh refused {value!r}: {exc}") from None
    return c
