"""The python-can bus described by :class:`BusSettings` (the shell maps ``can.*`` onto it).

Only the interfaces the project supports are opened: ``socketcan`` (can0, vcan0), ``slcan``
(USB-CAN adapters through pyserial), ``virtual`` (in-process, tests) and ``remote``
(python-can-remote on 127.0.0.1). ``udp_multicast`` is refused on purpose (loopback-only rule).
"""

from __future__ import annotations

import can

from agv_runtime.drivers.cia402.settings import BusSettings

SUPPORTED_INTERFACES = ("socketcan", "slcan", "virtual", "remote")


class BusOpenError(Exception):
    """The configured CAN bus cannot be opened; the message names interface and channel."""


def open_bus(cfg: BusSettings) -> can.BusABC:
    """Open the bus ``cfg`` describes; raises :class:`BusOpenError` with a one-line reason."""
    if cfg.interface not in SUPPORTED_INTERFACES:
        raise BusOpenError(f"can.interface {cfg.interface!r} is not supported (use one of {', '.join(SUPPORTED_INTERFACES)})")
    kwargs: dict = {}
    if cfg.interface == "socketcan":
        # python-can cannot set the bit rate here: `ip link set can0 type can bitrate ...`.
        kwargs["receive_own_messages"] = False
    elif cfg.interface == "slcan":
        kwargs["bitrate"] = cfg.bitrate
        kwargs["sleep_after_open"] = cfg.slcan_sleep_after_open
    elif cfg.interface == "virtual":
        kwargs["receive_own_messages"] = False
    elif cfg.interface == "remote":
        kwargs["bitrate"] = cfg.bitrate
    try:
        return can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusOpenError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {exc}") from None
    except Exception as exc:  # third-party interfaces raise their own types (e.g. websocket errors)
        raise BusOpenError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {type(exc).__name__}: {exc}") from None


def message(cob_id: int, data: bytes) -> can.Message:
    """A CANopen frame: 11-bit id (python-can defaults to 29-bit, §3)."""
    return can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)
