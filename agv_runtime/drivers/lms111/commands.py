"""Parameter layouts of the LMS111 configuration commands (lms111.md §2), shared by client and mock.

Every layout is a list of typed :class:`~agv_runtime.drivers.lms111.values.Param`, so one definition serves
CoLa A and CoLa B.
"""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.drivers.lms111.values import Param, byte, i32, string, u8, u16, u32

# user level -> password hash (TROB factoryReset.py, sick_scan_xd launch files, OpenLMS111)
ACCESS_LEVELS: dict[int, int] = {2: 0xB21ACE26, 3: 0xF4724744, 4: 0x81BE23AA}
AUTHORIZED_CLIENT = 3

# The LMS111 field of view in 1/10000 degree, SICK frame (-45..225 deg).
FOV_START = -450000
FOV_STOP = 2250000


def login_params(level: int = AUTHORIZED_CLIENT) -> list[Param]:
    """``sMN SetAccessMode 03 F4724744`` (level 3, "authorized client")."""
    return [byte(level), u32(ACCESS_LEVELS[level])]


@dataclass(frozen=True)
class ScanConfig:
    """LMPscancfg / mLMPsetscancfg: frequency 1/100 Hz, resolution and angles 1/10000 degree."""

    frequency: int = 5000
    sectors: int = 1
    resolution: int = 5000
    start_angle: int = FOV_START
    stop_angle: int = FOV_STOP

    def params(self) -> list[Param]:
        return [u32(self.frequency), u16(self.sectors), u32(self.resolution), i32(self.start_angle), i32(self.stop_angle)]

    @classmethod
    def read(cls, r) -> ScanConfig:
        return cls(r.u32("scan frequency"), r.u16("sectors"), r.u32("angular resolution"),
                   r.i32("start angle"), r.i32("stop angle"))

    @classmethod
    def from_hz_deg(cls, frequency_hz: float, resolution_deg: float) -> ScanConfig:
        return cls(int(round(frequency_hz * 100)), 1, int(round(resolution_deg * 10000)))

    @property
    def frequency_hz(self) -> float:
        return self.frequency / 100.0

    @property
    def resolution_deg(self) -> float:
        return self.resolution / 10000.0


@dataclass(frozen=True)
class OutputRange:
    """LMPoutputRange: the part of the field of view that is sent (1/10000 degree)."""

    sectors: int = 1
    resolution: int = 5000
    start_angle: int = FOV_START
    stop_angle: int = FOV_STOP

    def params(self) -> list[Param]:
        return [u16(self.sectors), u32(self.resolution), i32(self.start_angle), i32(self.stop_angle)]

    @classmethod
    def read(cls, r) -> OutputRange:
        return cls(r.u16("sectors"), r.u32("angular resolution"), r.i32("start angle"), r.i32("stop angle"))


@dataclass(frozen=True)
class DataConfig:
    """LMDscandatacfg (12 CoLa A tokens / 13 CoLa B bytes, LMS500 OI p.90-91).

    ``echoes`` is the output-channel echo mask (1 = DIST1, 3 = DIST1+DIST2); ``remission`` adds
    RSSI channels, ``remission_16bit`` picks 16-bit (else 8-bit) RSSI.
    """

    echoes: int = 1
    remission: bool = False
    remission_16bit: bool = True
    unit: int = 0
    encoder: int = 0
    position: bool = False
    device_name: bool = False
    comment: bool = False
    time: bool = False
    output_interval: int = 1

    def params(self) -> list[Param]:
        return [
            byte(self.echoes), byte(0), u8(int(self.remission)), u8(int(self.remission_16bit)), u8(self.unit),
            byte(self.encoder), byte(0), u8(int(self.position)), u8(int(self.device_name)),
            u8(int(self.comment)), u8(int(self.time)), u16(self.output_interval),
        ]

    @classmethod
    def read(cls, r) -> DataConfig:
        echoes = r.byte("output channel")
        r.byte("output channel")
        remission = r.u8("remission")
        res = r.u8("remission resolution")
        unit = r.u8("unit")
        enc = r.byte("encoder")
        r.byte("encoder")
        with_pos, with_name, with_comment, with_time = (
            bool(r.u8(what)) for what in ("position", "device name", "comment", "time"))
        interval = r.u16("output interval")
        return cls(echoes, bool(remission), bool(res), unit, enc, with_pos, with_name, with_comment, with_time, interval)


@dataclass(frozen=True)
class DeviceStatus:
    """sRA STlms: status code (7 = ready for measurement), temperature flag, clock, LEDs."""

    status: int
    temperature_bad: int = 0
    time: str = "00:00:00"
    date: str = "01.01.1970"
    led1: int = 0
    led2: int = 0
    led3: int = 0

    def params(self) -> list[Param]:
        return [u16(self.status), u16(self.temperature_bad), string(self.time), string(self.date),
                u16(self.led1), u16(self.led2), u16(self.led3)]

    @classmethod
    def read(cls, r) -> DeviceStatus:
        return cls(r.u16("status"), r.u16("temperature flag"), r.string("time"), r.string("date"),
                   r.u16("LED1"), r.u16("LED2"), r.u16("LED3"))
