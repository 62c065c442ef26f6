"""`vda5050.*`: the VDA 5050 2.1 fleet interface over MQTT (metres, seconds, radians)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Literal, Optional

from agv_runtime.config.loader import ConfigError, spec

# VDA 5050 §6.3: topic levels use A-Z a-z 0-9 _ . : - and never '/', '$', '+' or '#'.
_LEVEL = re.compile(r"^[A-Za-z0-9_.:\-]+$")


@dataclass(frozen=True)
class Vda5050TlsConfig:
    """TLS to the broker; paths relative to the config file's folder."""

    enabled: bool = spec(False, doc="connect with TLS (mqtts)")
    ca_certificate: Optional[str] = spec(None, doc="CA certificate (PEM) that signed the broker's; null = system CAs")
    certificate: Optional[str] = spec(None, doc="client certificate (PEM) for mutual TLS")
    private_key: Optional[str] = spec(None, doc="client private key (PEM) for mutual TLS")
    insecure: bool = spec(False, doc="skip the broker host-name check (test set-ups only)")

    def validate(self) -> None:
        if (self.certificate is None) != (self.private_key is None):
            raise ConfigError("private_key", "certificate and private_key must be given together")


@dataclass(frozen=True)
class Vda5050Config:
    enabled: bool = spec(False, doc="run the VDA 5050 interface (MQTT client beside Zenoh telemetry)")
    interface_name: str = spec("uagv", doc="first topic level: <interface_name>/<major_version>/<manufacturer>/<serial>/<topic>")
    major_version: str = spec("v2", doc="second topic level (the protocol major version, 'v' + digits)")
    manufacturer: str = spec("agv-runtime", doc="third topic level and header manufacturer")
    serial_number: Optional[str] = spec(None, doc="fourth topic level and header serialNumber; null = telemetry.robot_id")
    broker_host: str = spec("127.0.0.1", doc="MQTT broker host")
    broker_port: int = spec(1883, ge=1, le=65535, doc="MQTT broker port")
    protocol: Literal["3.1.1", "5"] = spec("3.1.1", doc="MQTT protocol version")
    keepalive: int = spec(15, ge=2, le=65535, doc="MQTT keep-alive (s); the broker sends the last will after ~1.5x this of silence")
    credentials_file: Optional[str] = spec(
        None, doc="YAML file with 'username' and 'password' for the broker (never put them in this config)")
    tls: Vda5050TlsConfig = field(default_factory=Vda5050TlsConfig)
    reconnect_min: float = spec(0.5, gt=0.0, doc="first reconnect delay after the broker is lost (s); doubles up to reconnect_max")
    reconnect_max: float = spec(30.0, gt=0.0, doc="longest reconnect delay (s)")
    state_period: float = spec(1.0, gt=0.0, le=30.0, doc="state is published on every event and at least this often (s)")
    visualization_rate: float = spec(10.0, ge=0.0, le=50.0, doc="visualization messages per second (0 = none)")
    inbound_queue: int = spec(64, ge=1, doc="received order/instantActions messages buffered for the control loop")
    outbound_queue: int = spec(256, ge=8, doc="messages buffered for the publisher thread (oldest dropped)")
    default_deviation_xy: float = spec(
        0.3, gt=0.0, doc="node deviation radius (m) when an order gives none or 0: start check and traversal")
    default_deviation_theta: float = spec(
        0.1, gt=0.0, le=3.15, doc="orientation tolerance (rad) at a node with theta but no allowedDeviationTheta")
    min_deviation_xy: float = spec(
        0.05, gt=0.0, doc="smallest position tolerance the vehicle attempts (m); tighter allowedDeviationXY is raised to it")
    min_deviation_theta: float = spec(
        0.02, gt=0.0, doc="smallest orientation tolerance the vehicle attempts (rad)")
    new_base_distance: float = spec(
        3.0, ge=0.0, doc="newBaseRequest is set when the robot is this close (m) to the decision point and a horizon exists")
    route_retry: float = spec(5.0, gt=0.0, doc="a node goal whose plan failed while driving is retried after this (s)")
    battery_charge: float = spec(100.0, ge=0.0, le=100.0, doc="batteryState.batteryCharge (%) until a battery source exists")
    battery_voltage: Optional[float] = spec(None, gt=0.0, doc="batteryState.batteryVoltage (V); null = not reported")
    operating_mode: Literal["AUTOMATIC", "SEMIAUTOMATIC", "MANUAL", "SERVICE", "TEACHIN"] = spec(
        "AUTOMATIC", doc="state.operatingMode")
    series_name: str = spec("agv-runtime", doc="factsheet typeSpecification.seriesName")
    agv_class: Literal["FORKLIFT", "CONVEYOR", "TUGGER", "CARRIER"] = spec("CARRIER", doc="factsheet agvClass")
    max_load_mass: float = spec(0.0, ge=0.0, doc="factsheet maxLoadMass (kg)")
    height_max: float = spec(0.5, gt=0.0, doc="vehicle height (m): factsheet heightMax, checked against edge maxHeight")
    max_nodes: int = spec(1000, ge=2, doc="largest order (nodes) accepted; factsheet maxArrayLens order.nodes")

    def validate(self) -> None:
        for name in ("interface_name", "manufacturer"):
            value = getattr(self, name)
            if not _LEVEL.match(value):
                raise ConfigError(name, f"expected letters, digits, '_', '.', ':' or '-' (a topic level), got {value!r}")
        if not re.match(r"^v[0-9]+$", self.major_version):
            raise ConfigError("major_version", f"expected 'v' and digits (e.g. v2), got {self.major_version!r}")
        if self.serial_number is not None and not _LEVEL.match(self.serial_number):
            raise ConfigError("serial_number",
                              f"expected letters, digits, '_', '.', ':' or '-' (a topic level), got {self.serial_number!r}")
        if self.reconnect_max < self.reconnect_min:
            raise ConfigError("reconnect_max", f"expected >= reconnect_min ({self.reconnect_min}), got {self.reconnect_max}")
