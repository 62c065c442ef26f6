"""`telemetry.*`: Zenoh publishing, remote commands and the Zenoh session."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal, Optional

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class ZenohTlsConfig:
    """Paths relative to the config file's folder; used by `tls/...` endpoints."""

    root_ca_certificate: Optional[str] = spec(None, doc="CA that signed the peers' certificates (PEM)")
    certificate: Optional[str] = spec(None, doc="this robot's certificate (PEM), for listening and connecting")
    private_key: Optional[str] = spec(None, doc="this robot's private key (PEM)")
    enable_mtls: bool = spec(False, doc="require and verify client certificates")
    verify_name_on_connect: bool = spec(
        True,
        doc="check that the peer certificate's SAN names the host this robot connects to",
    )

    def validate(self) -> None:
        if (self.certificate is None) != (self.private_key is None):
            raise ConfigError("private_key", "certificate and private_key must be given together")
        if self.enable_mtls and (self.certificate is None or self.root_ca_certificate is None):
            raise ConfigError("enable_mtls", "mTLS needs root_ca_certificate, certificate and private_key")


@dataclass(frozen=True)
class ZenohSessionConfig:
    """The Zenoh session; defaults keep everything on 127.0.0.1 with no multicast."""

    config_file: Optional[str] = spec(
        None, doc="a complete Zenoh JSON5 config (e.g. config/zenoh/*.json5); then the keys below must stay default"
    )
    mode: Literal["peer", "client", "router"] = spec(
        "peer",
        doc="Zenoh session mode: peer (the robot listens, clients and peers connect), client (connects to a "
            "router), router",
    )
    listen: list[str] = spec(default_factory=lambda: ["tcp/127.0.0.1:7447"], doc="listen endpoints")
    connect: list[str] = spec(default_factory=list, doc="connect endpoints")
    multicast_scouting: bool = spec(False, doc="UDP multicast scouting (224.0.0.224:7446); off by default")
    gossip: bool = spec(False, doc="gossip scouting")
    lease_ms: int = spec(2000, ge=100, doc="link lease: a silent peer is declared dead after this (ms)")
    tls: ZenohTlsConfig = field(default_factory=ZenohTlsConfig)

    def validate(self) -> None:
        if self.config_file is not None:
            defaults = ZenohSessionConfig()
            for name in ("mode", "listen", "connect", "multicast_scouting", "gossip", "lease_ms", "tls"):
                if getattr(self, name) != getattr(defaults, name):
                    raise ConfigError(name, "must not be set together with config_file (put it in the file)")


_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass(frozen=True)
class TelemetryConfig:
    enabled: bool = spec(True, doc="run the Zenoh node (state, scans, paths, diagnostics, commands)")
    robot_id: str = spec("robot1", doc="key chunk: agv/<robot_id>/... (letters, digits, _, -)")
    accept_commands: bool = spec(
        False,
        doc="accept cmd/goal, cmd/stop, cmd/release, cmd/initial_pose (else each is refused on cmd/rejected "
            "with the reason)",
    )
    scan_decimation: int = spec(5, ge=1, doc="publish every N-th scan on agv/<robot_id>/scan")
    scan_beam_step: int = spec(1, ge=1, doc="publish every N-th beam of a published scan")
    diagnostics_period: float = spec(1.0, gt=0.0, doc="agv/<robot_id>/diagnostics period (s)")
    command_queue_size: int = spec(16, ge=1, doc="remote commands buffered for the loop; beyond it they are refused")
    zenoh: ZenohSessionConfig = field(default_factory=ZenohSessionConfig)

    def validate(self) -> None:
        if not _ID.match(self.robot_id):
            raise ConfigError("robot_id", f"expected letters, digits, '_' or '-', got {self.robot_id!r}")
