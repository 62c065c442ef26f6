"""Asyncio client for the SICK LMS111: start-up, scan stream, supervision, reconnect (thin shell).

Start-up (lms111.md §2 "Startup sequences", §6.8): ``SetAccessMode 03 F4724744`` -> read
``LMPscancfg`` -> ``mLMPsetscancfg`` if the device differs from ``lidar.frequency/resolution``
-> ``LMDscandatacfg`` -> ``LMCstartmeas`` -> poll ``STlms`` until 7 -> ``Run`` ->
``sEN LMDscandata 1``. One command is outstanding at a time; its reply is matched by command
name among interleaved scans and unsolicited telegrams; ``sFA`` becomes :class:`SopasError`.

Supervision: no scan for ``stale_periods`` scan periods emits a ``stale`` event (the runtime stops
the wheels on it); no scan for ``stream_timeout`` drops the connection, and :meth:`run` reconnects
with exponential backoff, forever, re-running the start-up. Cancelling :meth:`run` (or
:meth:`run_once`) sends ``sEN LMDscandata 0``, logs in again (``Run`` logged out, and
``LMCstopmeas`` is a level-3 method like ``LMCstartmeas`` [inference]) and sends ``LMCstopmeas``
before closing.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Optional

from agv_runtime.drivers.lms111.commands import DataConfig, DeviceStatus, ScanConfig, login_params
from agv_runtime.drivers.lms111.convert import MountPose, ScanFrame, to_scan
from agv_runtime.drivers.lms111.errors import (
    SCANCFG_ERRORS,
    STLMS_STATES,
    DecodeError,
    LidarError,
    Lms111Error,
    ReplyTimeout,
    SopasError,
    StartupError,
    StreamLost,
)
from agv_runtime.drivers.lms111.framing import FramerStats, make_framer
from agv_runtime.drivers.lms111.scandata import decode_scandata
from agv_runtime.drivers.lms111.settings import Lms111Settings
from agv_runtime.drivers.lms111.telegram import ANSWER_TYPES, Telegram, build_telegram, parse_telegram
from agv_runtime.drivers.lms111.values import Param, u8

READY_FOR_MEASUREMENT = 7
_READ_SIZE = 65536


@dataclass(frozen=True)
class LidarEvent:
    """A state change of the client. ``kind`` is one of: connecting, started, stale, resumed,
    disconnected (``error`` holds the cause), reconnecting, stopped, callback_error (``on_scan``
    raised; the stream goes on). ``stamp`` is on the client's clock (s)."""

    kind: str
    message: str
    stamp: float
    error: Optional[BaseException] = None


@dataclass
class ClientStats:
    """Counters over the client's lifetime (all connections)."""

    scans: int = 0
    bad_telegrams: int = 0  # framed but undecodable telegrams (dropped)
    unexpected: int = 0  # well-formed telegrams nobody waited for (e.g. unsolicited sRA)
    stale_events: int = 0
    connections: int = 0  # successful start-ups
    failures: int = 0  # connections that ended in an error
    callback_errors: int = 0
    framing: FramerStats = field(default_factory=FramerStats)

    @property
    def dropped(self) -> int:
        """Every telegram (or telegram-like chunk) that was thrown away."""
        f = self.framing
        return self.bad_telegrams + f.bad_checksums + f.truncated + f.oversized


class _Pending:
    __slots__ = ("kinds", "name", "future", "request")

    def __init__(self, kinds: tuple[str, ...], name: str, future: asyncio.Future, request: str):
        self.kinds = kinds
        self.name = name
        self.future = future
        self.request = request


class Lms111Client:
    """Streams scans from an LMS111 (real or mock) as :class:`ScanFrame` to ``on_scan``.

    ``cfg`` is the client's :class:`~agv_runtime.drivers.lms111.settings.Lms111Settings` (the shell
    maps ``lidar.*`` onto it); ``clock`` gives the host time (s) used for
    ``ScanFrame.received_at`` and the scan stamp.
    """

    def __init__(
        self,
        cfg: Lms111Settings,
        on_scan: Callable[[ScanFrame], None],
        on_event: Optional[Callable[[LidarEvent], None]] = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.cfg = cfg
        self.on_scan = on_scan
        self.on_event = on_event
        self.clock = clock
        self.mount = MountPose.from_settings(cfg)
        self.stats = ClientStats()
        self.scan_config: Optional[ScanConfig] = None
        self._connected = False
        self._monitoring = False
        self._pending: Optional[_Pending] = None
        self._writer: Optional[asyncio.StreamWriter] = None
        self._closed: Optional[BaseException] = None
        self._last_scan_at = 0.0
        self._stale = False
        self._frequency = float(cfg.frequency)

    # ------------------------------------------------------------ public

    @property
    def connected(self) -> bool:
        """True while scans are streaming (start-up done, stream not lost)."""
        return self._connected

    async def run(self) -> None:
        """Connect, start up, stream and reconnect with backoff, forever (until cancelled)."""
        delay = self.cfg.backoff_initial
        while True:
            try:
                await self.run_once()
            except (Lms111Error, OSError) as exc:
                self.stats.failures += 1
                self._emit("disconnected", str(exc), exc)
            if self._streamed:
                delay = self.cfg.backoff_initial
            self._emit("reconnecting", f"reconnecting in {delay:g} s")
            await asyncio.sleep(delay)
            delay = min(delay * 2.0, self.cfg.backoff_max)

    async def run_once(self) -> None:
        """One connection: start-up and stream until the stream is lost (raises LidarError,
        SopasError) or the task is cancelled (clean shutdown, then CancelledError)."""
        cfg = self.cfg
        self._streamed = False
        self._emit("connecting", f"connecting to {cfg.host}:{cfg.port} ({cfg.dialect})")
        try:
            reader, writer = await asyncio.wait_for(asyncio.open_connection(cfg.host, cfg.port), cfg.connect_timeout)
        except TimeoutError:
            raise LidarError(f"cannot reach {cfg.host}:{cfg.port}: no answer within {cfg.connect_timeout:g} s") from None
        except OSError as exc:
            reason = os.strerror(exc.errno) if exc.errno else str(exc)
            raise LidarError(f"cannot reach {cfg.host}:{cfg.port}: {reason}") from None
        self._writer = writer
        self._closed = None
        framer = make_framer(cfg.dialect, cfg.max_telegram_bytes, self.stats.framing)
        rx = asyncio.ensure_future(self._receive(reader, framer))
        try:
            await self._startup()
            self._connected = True
            self._streamed = True
            self.stats.connections += 1
            self._stale = False
            self._last_scan_at = self.clock()
            self._monitoring = True
            self._emit("started", f"streaming from {cfg.host}:{cfg.port} at {self._frequency:g} Hz")
            # asyncio.wait, not `await rx`: cancelling us must not cancel the receiver, which
            # still has to deliver the shutdown replies.
            await asyncio.wait([rx])
            rx.result()
            raise StreamLost("receiver stopped")  # not reached: _receive only ends by raising
        except asyncio.CancelledError:
            self._monitoring = False
            if self._closed is None:
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(self._shutdown(), cfg.shutdown_timeout)
            self._emit("stopped", "stopped (sEN LMDscandata 0, login, LMCstopmeas)")
            raise
        finally:
            self._connected = False
            self._monitoring = False
            rx.cancel()
            with contextlib.suppress(BaseException):
                await rx
            writer.close()
            with contextlib.suppress(BaseException):
                await asyncio.wait_for(writer.wait_closed(), 0.5)
            self._writer = None

    async def request(self, kind: str, name: str, params: list[Param] | tuple = ()) -> Telegram:
        """Send one command and return its reply (raises SopasError on sFA, ReplyTimeout)."""
        if self._writer is None or self._closed is not None:
            raise StreamLost(f"not connected ({self._closed or 'no connection'})")
        if self._pending is not None:
            raise LidarError("one command at a time (the device answers sFA 13 otherwise)")
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        label = f"{kind} {name}"
        self._pending = _Pending(ANSWER_TYPES[kind], name, fut, label)
        try:
            self._writer.write(build_telegram(kind, name, params, self.cfg.dialect))
            await self._writer.drain()
            return await asyncio.wait_for(fut, self.cfg.reply_timeout)
        except TimeoutError:
            raise ReplyTimeout(
                f"no reply to {label} from {self.cfg.host}:{self.cfg.port} within {self.cfg.reply_timeout:g} s"
                f" (is lidar.dialect={self.cfg.dialect} right for this port?)"
            ) from None
        finally:
            self._pending = None

    # ------------------------------------------------------------ start-up / shutdown

    async def _startup(self) -> None:
        cfg = self.cfg
        r = (await self.request("sMN", "SetAccessMode", login_params())).reader()
        if r.u8("SetAccessMode result") != 1:
            raise StartupError("login refused: sAN SetAccessMode 0 (wrong password for level 3)")
        current = ScanConfig.read((await self.request("sRN", "LMPscancfg")).reader())
        want = ScanConfig.from_hz_deg(cfg.frequency, cfg.resolution)
        if cfg.apply_scan_config and (current.frequency, current.resolution) != (want.frequency, want.resolution):
            r = (await self.request("sMN", "mLMPsetscancfg", want.params())).reader()
            status = r.u8("mLMPsetscancfg status")
            if status != 0:
                raise StartupError(
                    f"mLMPsetscancfg {cfg.frequency:g} Hz / {cfg.resolution:g} deg refused: status {status}"
                    f" ({SCANCFG_ERRORS.get(status, 'unknown')})"
                )
            current = ScanConfig.read(r)
        self.scan_config = current
        self._frequency = current.frequency_hz or float(cfg.frequency)
        data_cfg = DataConfig(remission=cfg.intensities, remission_16bit=True)
        await self.request("sWN", "LMDscandatacfg", data_cfg.params())
        r = (await self.request("sMN", "LMCstartmeas")).reader()
        code = r.u8("LMCstartmeas result")
        if code != 0:
            raise StartupError(f"LMCstartmeas refused: result {code} (1 = not allowed)")
        deadline = self.clock() + cfg.startup_timeout
        while True:
            st = DeviceStatus.read((await self.request("sRN", "STlms")).reader())
            if st.status == READY_FOR_MEASUREMENT:
                break
            if self.clock() >= deadline:
                raise StartupError(
                    f"device not ready after {cfg.startup_timeout:g} s: STlms = {st.status}"
                    f" ({STLMS_STATES.get(st.status, 'unknown')}), expected 7 (ready for measurement)"
                )
            await asyncio.sleep(cfg.status_poll_interval)
        r = (await self.request("sMN", "Run")).reader()
        if r.u8("Run result") != 1:
            raise StartupError("sMN Run refused (sAN Run 0)")
        r = (await self.request("sEN", "LMDscandata", [u8(1)])).reader()
        if r.u8("sEA LMDscandata") != 1:
            raise StartupError("scan subscription refused (sEA LMDscandata 0)")

    async def _shutdown(self) -> None:
        with contextlib.suppress(Lms111Error, OSError):
            await self.request("sEN", "LMDscandata", [u8(0)])
        # LMCstopmeas is a level-3 method like LMCstartmeas, and Run logged us out.
        with contextlib.suppress(Lms111Error, OSError):
            await self.request("sMN", "SetAccessMode", login_params())
        with contextlib.suppress(Lms111Error, OSError):
            await self.request("sMN", "LMCstopmeas")

    # ------------------------------------------------------------ receiving

    async def _receive(self, reader: asyncio.StreamReader, framer) -> None:
        try:
            while True:
                timeout = None
                if self._monitoring:
                    period = 1.0 / self._frequency
                    limit = self.cfg.stream_timeout if self._stale else self.cfg.stale_periods * period
                    timeout = max(0.0, limit - (self.clock() - self._last_scan_at))
                try:
                    # asyncio.timeout, not wait_for: wait_for wraps every read in a new Task
                    # (50 reads/s at 50 Hz); timeout() only arms a timer handle.
                    async with asyncio.timeout(timeout):
                        data = await reader.read(_READ_SIZE)
                except TimeoutError:
                    if not self._monitoring:
                        continue
                    if not self._stale:
                        self._stale = True
                        self.stats.stale_events += 1
                        self._emit("stale", f"no scan for {self.cfg.stale_periods:g} scan periods")
                        continue
                    raise StreamLost(f"no scan for {self.cfg.stream_timeout:g} s") from None
                if not data:
                    raise StreamLost(f"{self.cfg.host}:{self.cfg.port} closed the connection")
                for frame in framer.feed(data):
                    self._dispatch(frame)
        except asyncio.CancelledError:
            self._fail_pending(StreamLost("connection closed"))
            raise
        except (OSError, StreamLost) as exc:
            err = exc if isinstance(exc, StreamLost) else StreamLost(f"connection to {self.cfg.host}:{self.cfg.port} lost: {exc}")
            self._closed = err
            self._fail_pending(err)
            raise err from None

    def _fail_pending(self, exc: BaseException) -> None:
        p = self._pending
        if p is not None and not p.future.done():
            p.future.set_exception(exc)

    def _dispatch(self, frame: bytes) -> None:
        try:
            tel = parse_telegram(frame, self.cfg.dialect)
        except DecodeError:
            self.stats.bad_telegrams += 1
            return
        p = self._pending
        if tel.name == "LMDscandata" and (tel.kind == "sSN" or (tel.kind == "sRA" and (p is None or p.name != "LMDscandata"))):
            self._handle_scan(frame)
            return
        if p is not None and not p.future.done():
            if tel.kind == "sFA":
                try:
                    code = tel.error_code
                except DecodeError:
                    code = None
                if code is None:  # an sFA that does not decode
                    self.stats.bad_telegrams += 1
                    return
                p.future.set_exception(SopasError(code, p.request))
                return
            if tel.name == p.name and tel.kind in p.kinds:
                p.future.set_result(tel)
                return
            if tel.name == p.name and tel.kind == "sMA":
                return  # method acknowledged; the sAN follows later
        self.stats.unexpected += 1

    def _handle_scan(self, frame: bytes) -> None:
        received = self.clock()
        try:
            d = decode_scandata(frame, self.cfg.dialect)
            # The stamp is the first beam's time: the transmission delay from the device's two clocks.
            delay_s = ((d.time_of_transmission_us - d.time_since_startup_us) & 0xFFFFFFFF) * 1e-6
            if d.frequency_hz > 0:
                self._frequency = d.frequency_hz
            if not delay_s < 2.0 / self._frequency:
                delay_s = 0.0
            scan = to_scan(d, self.mount, received - delay_s, self.cfg.range_min, self.cfg.range_max)
        except DecodeError:
            self.stats.bad_telegrams += 1
            return
        sf = ScanFrame(scan, frame, d.scan_counter, d.telegram_counter, d.time_since_startup_us,
                       d.frequency_hz, received, d)
        self.stats.scans += 1
        self._last_scan_at = received
        if self._stale:
            self._stale = False
            self._emit("resumed", "scans resumed")
        try:
            self.on_scan(sf)
        except Exception as exc:  # a consumer bug must not kill the sensor link
            self.stats.callback_errors += 1
            self._emit("callback_error", f"on_scan raised {type(exc).__name__}: {exc}", exc)

    def _emit(self, kind: str, message: str, error: Optional[BaseException] = None) -> None:
        if self.on_event is not None:
            self.on_event(LidarEvent(kind, message, self.clock(), error))

    _streamed = False
