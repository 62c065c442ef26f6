"""A mock SICK LMS111 TCP server that behaves like the device (lms111.md §1-§4).

One dialect per server (CoLa A or CoLa B, as a device port); telegrams in the other dialect get
no answer, like the real device. It uses the driver's codec (framers, telegram builder,
LMDscandata encoder), so there is one codec per protocol.

Device behaviour: user levels (SetAccessMode 2/3/4 with the real passwords; a login pauses
measuring until ``Run``, §6.8), scan configuration (mLMPsetscancfg: 25/50 Hz, 0.25/0.5 deg,
status codes 1-4), output range, LMDscandatacfg (RSSI 8/16 bit, time block, device name),
measurement start/stop and STlms states, per-connection ``sEN LMDscandata`` subscriptions,
streaming at the configured frequency with device-wide telegram and scan counters and µs
timestamps since power-on. Unknown variables answer ``sFA 3``, unknown methods ``sFA 2``,
missing parameters ``sFA 8``, extra parameters ``sFA 7``, missing rights ``sFA 1``/``sFA A``
([inference] per §1.5).

Fault switches (:class:`MockFaults`, changeable while running), :meth:`drop_connections` and
:meth:`restart` (a power cycle: the link drops, the port refuses for a while, then STlms answers
"initialisation" before the device streams again).
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from agv_runtime.devtools.mock_lidar.sources import ScanSource, resample, room_profile
from agv_runtime.drivers.lms111.commands import (
    ACCESS_LEVELS,
    FOV_START,
    FOV_STOP,
    DataConfig,
    DeviceStatus,
    OutputRange,
    ScanConfig,
)
from agv_runtime.drivers.lms111.errors import DecodeError
from agv_runtime.drivers.lms111.framing import make_framer, unwrap_frame
from agv_runtime.drivers.lms111.scandata import Channel, DeviceTime, ScanData, encode_scandata
from agv_runtime.drivers.lms111.telegram import Telegram, build_error, build_telegram, parse_telegram
from agv_runtime.drivers.lms111.values import Param, string, u8, u32

LMS111_FREQUENCIES = (2500, 5000)
LMS111_RESOLUTIONS = (2500, 5000)
DEFAULT_PORTS = {"cola-a": 2111, "cola-b": 2112}

# sFA codes the mock uses
ACCESS_DENIED = 1
UNKNOWN_METHOD = 2
UNKNOWN_VARIABLE = 3
BUFFER_OVERFLOW = 7
BUFFER_UNDERFLOW = 8
WRITE_ACCESS_DENIED = 10
UNKNOWN_COLA_COMMAND = 12
EVENT_UNKNOWN = 15
COLA_A_INVALID_CHARACTER = 17


@dataclass
class MockFaults:
    """Fault switches; each can be flipped while the mock runs."""

    stall_stream: bool = False  # keep the connection, send no scans
    garbage_bytes: int = 0  # random bytes sent before every telegram
    split_telegrams: bool = False  # send every telegram in several small writes
    corrupt_every: int = 0  # corrupt every Nth scan telegram (CoLa B: checksum; CoLa A: a data digit)
    startup_delay: float = 0.0  # STlms stays 5 ("in preparation") this long after LMCstartmeas
    drop_after_scans: int = 0  # close every connection after this many streamed scans (0 = never)
    ignore_commands: bool = False  # answer nothing (like a wrong dialect)


@dataclass
class MockStats:
    connections: int = 0
    commands: int = 0
    errors_sent: int = 0
    scans_sent: int = 0
    ignored_telegrams: int = 0
    restarts: int = 0  # power cycles (:meth:`MockLms111.restart`) completed
    not_ready_answers: int = 0  # STlms replies other than 7


class _Conn:
    def __init__(self, writer: asyncio.StreamWriter):
        self.writer = writer
        self.queue: asyncio.Queue = asyncio.Queue()
        self.level = 0
        self.subscribed = False
        self.scans_sent = 0
        self.closed = False


class MockLms111:
    """Mock LMS111 on ``host:port`` (port 0 picks a free one; see :attr:`port` after start).

    ``source(t_s) -> ranges_m`` (SICK beam order, NaN = no return) gives each scan; ``t_s`` is the
    time since the mock started.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        dialect: str = "cola-a",
        frequency: float = 50.0,
        resolution: float = 0.5,
        source: Optional[ScanSource] = None,
        faults: Optional[MockFaults] = None,
        serial_number: int = 18090362,
        seed: int = 0,
        config_delay: float = 0.0,
    ):
        self.host = host
        self._port = port
        self.dialect = dialect
        self.scan_config = ScanConfig.from_hz_deg(frequency, resolution)
        if self.scan_config.frequency not in LMS111_FREQUENCIES or self.scan_config.resolution not in LMS111_RESOLUTIONS:
            raise ValueError("the LMS111 runs at 25/50 Hz and 0.25/0.5 degrees")
        self.output_range = OutputRange(1, self.scan_config.resolution, FOV_START, FOV_STOP)
        self.data_config = DataConfig(time=True)  # as in the real LMS111 capture
        self.source = source if source is not None else room_profile()
        self.faults = faults if faults is not None else MockFaults()
        self.stats = MockStats()
        self.serial_number = serial_number
        self.location_name = "not defined"
        self.config_delay = config_delay  # extra "in preparation" time after mLMPsetscancfg
        self._rng = random.Random(seed)
        self._server: Optional[asyncio.base_events.Server] = None
        self._conns: set[_Conn] = set()
        self._tasks: set[asyncio.Task] = set()
        self._stream_task: Optional[asyncio.Task] = None
        self._t0 = 0.0  # loop time of "power on"
        self._started_at = 0.0
        self.measuring = True  # the device measures after power-on
        self.config_mode = False  # logged in: measuring paused until Run
        self._ready_at = 0.0
        self.telegram_counter = 0
        self.scan_counter = 0
        self._last_scan: Optional[ScanData] = None
        self.powered = True  # False while :meth:`restart` has it off (no TCP listener)
        self._init_until = 0.0  # STlms 1 (initialisation) until this loop time after power-on
        self._restart_task: Optional[asyncio.Task] = None

    # ------------------------------------------------------------ lifecycle

    @property
    def port(self) -> int:
        return self._port

    async def start(self) -> MockLms111:
        loop = asyncio.get_running_loop()
        self._started_at = loop.time()
        self._t0 = self._started_at - 10.0  # the device has been on for 10 s
        self._server = await asyncio.start_server(self._on_client, self.host, self._port)
        self._port = self._server.sockets[0].getsockname()[1]
        self._stream_task = asyncio.ensure_future(self._stream())
        return self

    def restart(self, offline: float = 2.0, not_ready: float = 3.0) -> asyncio.Task:
        """Power-cycle the device, as a real LMS111 after a supply dip or ``mSCreboot``: every
        connection drops and the port refuses connections for ``offline`` s; then it listens
        again on the same port, its µs clock and telegram/scan counters restart from zero, it
        is logged out and measuring, but STlms answers 1 (initialisation) for ``not_ready`` s
        and no scan is produced before that; then 7 and the stream flows to whoever subscribes
        again. Returns the task doing it (call from the event loop)."""
        async def cycle() -> None:
            loop = asyncio.get_running_loop()
            self.powered = False
            server, self._server = self._server, None
            if server is not None:
                server.close()
            self.drop_connections()
            if server is not None:
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(server.wait_closed(), 1.0)
            await asyncio.sleep(offline)
            now = loop.time()
            self._t0 = now
            self.telegram_counter = 0
            self.scan_counter = 0
            self.measuring = True
            self.config_mode = False
            self._init_until = self._ready_at = now + max(0.0, not_ready)
            self._server = await asyncio.start_server(self._on_client, self.host, self._port)
            self.powered = True
            self.stats.restarts += 1

        self._restart_task = asyncio.ensure_future(cycle())
        return self._restart_task

    async def stop(self) -> None:
        if self._restart_task is not None and not self._restart_task.done():
            self._restart_task.cancel()
            with contextlib.suppress(BaseException):
                await self._restart_task
        if self._stream_task is not None:
            self._stream_task.cancel()
            with contextlib.suppress(BaseException):
                await self._stream_task
        if self._server is not None:
            self._server.close()
        self.drop_connections()
        for t in list(self._tasks):
            t.cancel()
        for t in list(self._tasks):
            with contextlib.suppress(BaseException):
                await t
        if self._server is not None:
            with contextlib.suppress(BaseException):
                await asyncio.wait_for(self._server.wait_closed(), 1.0)
        self._server = None

    async def serve_forever(self) -> None:
        if self._server is None:
            await self.start()
        try:
            await asyncio.Event().wait()
        finally:
            await self.stop()

    async def __aenter__(self) -> MockLms111:
        return await self.start()

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    @property
    def connections(self) -> int:
        return len(self._conns)

    def drop_connections(self) -> None:
        """Close every client connection now (fault: the device drops the link)."""
        for c in list(self._conns):
            self._close(c)

    # ------------------------------------------------------------ device state

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    def _device_us(self, t: float) -> int:
        return int(round((t - self._t0) * 1e6)) & 0xFFFFFFFF

    def status_code(self) -> int:
        """STlms status: 7 ready/measuring, 5 in preparation, 3 idle, 1 initialisation (just
        powered on, :meth:`restart`)."""
        if self._now() < self._init_until:
            return 1
        if not self.measuring:
            return 3
        if self._now() < self._ready_at:
            return 5
        return 7

    def _producing(self) -> bool:
        return self.measuring and not self.config_mode and self._now() >= self._ready_at

    def beam_count(self) -> tuple[int, int]:
        """(index of the first beam sent, number of beams) for the current output range."""
        res = self.scan_config.resolution
        full = (FOV_STOP - FOV_START) // res + 1
        lo = max(FOV_START, self.output_range.start_angle)
        hi = min(FOV_STOP, self.output_range.stop_angle)
        first = max(0, -((FOV_START - lo) // res))  # ceil
        last = min(full - 1, (hi - FOV_START) // res)
        return first, max(0, last - first + 1)

    def make_scan(self, tick: float, now: float, command_type: str = "sSN") -> ScanData:
        """The LMDscandata content of one scan taken at loop time ``tick``."""
        cfg = self.scan_config
        res = cfg.resolution
        full = (FOV_STOP - FOV_START) // res + 1
        ranges = resample(self.source(tick - self._started_at), full)
        first, n = self.beam_count()
        r = ranges[first : first + n]
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(r) & (r >= 0.016) & (r <= 65.535)
        dist = np.where(ok, np.rint(np.where(ok, r, 0.0) * 1000.0), 0).astype(np.uint16)
        start = FOV_START + first * res
        chans16 = [Channel("DIST1", 1.0, 0.0, start, res, dist, 16)]
        if self.data_config.echoes & 2:
            chans16.append(Channel("DIST2", 1.0, 0.0, start, res, np.zeros_like(dist), 16))
        chans8: list[Channel] = []
        if self.data_config.remission:
            with np.errstate(divide="ignore", invalid="ignore"):
                rssi = np.where(ok, np.clip(2000.0 / np.maximum(r, 0.1), 0, 255), 0.0)
            if self.data_config.remission_16bit:
                chans16.append(Channel("RSSI1", 1.0, 0.0, start, res, rssi.astype(np.uint16), 16))
            else:
                chans8.append(Channel("RSSI1", 1.0, 0.0, start, res, rssi.astype(np.uint8), 8))
        uptime = tick - self._t0
        dtime = None
        if self.data_config.time:
            secs = int(uptime)
            dtime = DeviceTime(1970, 1, 1, (secs // 3600) % 24, (secs // 60) % 60, secs % 60,
                               int((uptime - secs) * 1e6))
        mf = int(round((3600000 / res) * cfg.frequency / 100 / 100))
        return ScanData(
            command_type=command_type,
            version=1,
            device_number=1,
            serial_number=self.serial_number,
            telegram_counter=self.telegram_counter,
            scan_counter=self.scan_counter,
            time_since_startup_us=self._device_us(tick),
            time_of_transmission_us=self._device_us(max(now, tick + 0.0031)),
            scan_frequency=cfg.frequency,
            measurement_frequency=mf,
            channels16=tuple(chans16),
            channels8=tuple(chans8),
            device_name=self.location_name[:16] if self.data_config.device_name else None,
            device_time=dtime,
        )

    # ------------------------------------------------------------ streaming

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        next_tick = loop.time()
        while True:
            period = 100.0 / self.scan_config.frequency
            next_tick += period
            delay = next_tick - loop.time()
            if delay < -period:
                # Fell behind by whole periods (a loaded machine): like the scanner, whose mirror
                # keeps turning, skip those scans but count them, so the scan counter and the
                # device clock stay on one grid (a gap of k in the counter is k periods).
                missed = int(-delay // period)
                next_tick += missed * period
                self.scan_counter = (self.scan_counter + missed) & 0xFFFF
                delay = next_tick - loop.time()
            await asyncio.sleep(max(0.0, delay))
            if not self._producing():
                continue
            self.scan_counter = (self.scan_counter + 1) & 0xFFFF
            tick = next_tick - 0.0031  # the first beam was measured before transmission
            scan = self.make_scan(tick, loop.time())
            self._last_scan = scan
            if self.faults.stall_stream:
                continue
            for c in list(self._conns):
                if not c.subscribed or c.closed:
                    continue
                self.telegram_counter = (self.telegram_counter + 1) & 0xFFFF
                frame = encode_scandata(replace(scan, telegram_counter=self.telegram_counter), self.dialect)
                self.stats.scans_sent += 1
                c.scans_sent += 1
                every = self.faults.corrupt_every
                if every and self.stats.scans_sent % every == 0:
                    frame = self._corrupt(frame)
                c.queue.put_nowait(frame)
                if self.faults.drop_after_scans and c.scans_sent >= self.faults.drop_after_scans:
                    c.queue.put_nowait(None)  # close after the queued telegrams

    def _corrupt(self, frame: bytes) -> bytes:
        b = bytearray(frame)
        if self.dialect == "cola-b":
            b[-1] ^= 0x5A
        else:
            # Replace a digit near the end of the data with a non-hex character.
            pos = len(b) // 2
            while b[pos] == 0x20:
                pos += 1
            b[pos] = ord("G")
        return bytes(b)

    # ------------------------------------------------------------ connections

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        conn = _Conn(writer)
        self._conns.add(conn)
        self.stats.connections += 1
        task = asyncio.current_task()
        assert task is not None  # a connection callback runs in its own task
        self._tasks.add(task)
        sender = asyncio.ensure_future(self._sender(conn))
        framer = make_framer(self.dialect, 65536)
        try:
            while not conn.closed:
                data = await reader.read(65536)
                if not data:
                    break
                for frame in framer.feed(data):
                    for reply in self._handle(conn, frame):
                        conn.queue.put_nowait(reply)
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self._close(conn)
            sender.cancel()
            with contextlib.suppress(BaseException):
                await sender
            self._tasks.discard(task)

    async def _sender(self, conn: _Conn) -> None:
        try:
            while True:
                frame = await conn.queue.get()
                if frame is None:
                    await conn.writer.drain()
                    self._close(conn)
                    return
                f = self.faults
                if f.garbage_bytes:
                    junk = bytes(self._rng.randrange(256) for _ in range(f.garbage_bytes))
                    conn.writer.write(junk)
                if f.split_telegrams and len(frame) > 1:
                    cuts = sorted(self._rng.sample(range(1, len(frame)), min(3, len(frame) - 1)))
                    for a, b in zip([0] + cuts, cuts + [len(frame)]):
                        conn.writer.write(frame[a:b])
                        await conn.writer.drain()
                        await asyncio.sleep(0.001)
                else:
                    conn.writer.write(frame)
                    await conn.writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass

    def _close(self, conn: _Conn) -> None:
        if conn.closed:
            return
        conn.closed = True
        conn.subscribed = False
        self._conns.discard(conn)
        with contextlib.suppress(Exception):
            conn.writer.close()

    # ------------------------------------------------------------ commands

    def _handle(self, conn: _Conn, frame: bytes) -> list[bytes]:
        if self.faults.ignore_commands:
            self.stats.ignored_telegrams += 1
            return []
        try:
            body, _ = unwrap_frame(frame, self.dialect)
        except DecodeError:
            self.stats.ignored_telegrams += 1
            return []
        head = body[:4]
        if len(head) < 3 or head[:1] != b"s" or not head[:3].isalpha():
            # Not a SOPAS telegram in this dialect: the device stays silent (§1.1).
            self.stats.ignored_telegrams += 1
            return []
        try:
            tel = parse_telegram(body, self.dialect)
        except DecodeError:
            return [self._error(UNKNOWN_COLA_COMMAND)]
        self.stats.commands += 1
        if self.dialect == "cola-a" and any(ch < 0x20 or ch > 0x7E for ch in tel.params):
            return [self._error(COLA_A_INVALID_CHARACTER)]  # binary in an ASCII frame (sick_scan_xd #128)
        handler = _HANDLERS.get((tel.kind, tel.name))
        if handler is None:
            if tel.kind in ("sRN", "sWN"):
                return [self._error(UNKNOWN_VARIABLE)]
            if tel.kind == "sMN":
                return [self._error(UNKNOWN_METHOD)]
            if tel.kind == "sEN":
                return [self._error(EVENT_UNKNOWN)]
            return [self._error(UNKNOWN_COLA_COMMAND)]
        r = tel.reader()
        try:
            out = handler(self, conn, tel, r)
            if out is not None and not isinstance(out, int) and not r.at_end():
                return [self._error(BUFFER_OVERFLOW)]
        except DecodeError as exc:
            code = BUFFER_UNDERFLOW if "ends" in exc.reason else (
                COLA_A_INVALID_CHARACTER if self.dialect == "cola-a" else BUFFER_UNDERFLOW)
            return [self._error(code)]
        if out is None:
            return []
        if isinstance(out, int):
            return [self._error(out)]
        return out

    def _error(self, code: int) -> bytes:
        self.stats.errors_sent += 1
        return build_error(code, self.dialect)

    def _reply(self, kind: str, name: str, params: list[Param] | tuple = ()) -> list[bytes]:
        return [build_telegram(kind, name, list(params), self.dialect, request=False)]


# Each handler reads its parameters from ``r`` and returns reply frames, an sFA code, or None.


def _set_access_mode(m: MockLms111, c: _Conn, t: Telegram, r):
    level = r.byte("level")
    password = r.u32("password")
    if ACCESS_LEVELS.get(level) == password:
        c.level = level
        m.config_mode = True  # a login stops measuring until Run (sick_scan_xd README l.1481)
        return m._reply("sAN", "SetAccessMode", [u8(1)])
    return m._reply("sAN", "SetAccessMode", [u8(0)])


def _run(m, c, t, r):
    c.level = 0
    m.config_mode = False
    return m._reply("sAN", "Run", [u8(1)])


def _needs(level: int, c: _Conn, code: int = ACCESS_DENIED):
    return None if c.level >= level else code


def _startmeas(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    if not m.measuring or m.faults.startup_delay > 0:
        m._ready_at = max(m._ready_at, m._now() + m.faults.startup_delay)
    m.measuring = True
    return m._reply("sAN", "LMCstartmeas", [u8(0)])


def _stopmeas(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    m.measuring = False
    return m._reply("sAN", t.name, [u8(0)])


def _stlms(m, c, t, r):
    up = int(m._now() - m._t0)
    clock = f"{(up // 3600) % 24:02d}:{(up // 60) % 60:02d}:{up % 60:02d}"
    status = m.status_code()
    if status != 7:
        m.stats.not_ready_answers += 1
    return m._reply("sRA", "STlms", DeviceStatus(status, 0, clock, "01.01.1970").params())


def _devicestate(m, c, t, r):
    return m._reply("sRA", "SCdevicestate", [u8(0 if m.config_mode else 1)])


def _read_scancfg(m, c, t, r):
    return m._reply("sRA", "LMPscancfg", m.scan_config.params())


def _set_scancfg(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    want = ScanConfig.read(r)
    bad_f = want.frequency not in LMS111_FREQUENCIES
    bad_r = want.resolution not in LMS111_RESOLUTIONS
    status = 3 if bad_f and bad_r else 1 if bad_f else 2 if bad_r else 0
    if status == 0 and not (FOV_START <= want.start_angle < want.stop_angle <= FOV_STOP):
        status = 4
    if status == 0:
        changed = (want.frequency, want.resolution) != (m.scan_config.frequency, m.scan_config.resolution)
        m.scan_config = ScanConfig(want.frequency, 1, want.resolution, FOV_START, FOV_STOP)
        m.output_range = replace(m.output_range, resolution=want.resolution)
        if changed:
            m._ready_at = m._now() + m.config_delay
    return m._reply("sAN", "mLMPsetscancfg", [u8(status)] + m.scan_config.params())


def _read_outputrange(m, c, t, r):
    return m._reply("sRA", "LMPoutputRange", m.output_range.params())


def _write_outputrange(m, c, t, r):
    if (err := _needs(3, c, WRITE_ACCESS_DENIED)) is not None:
        return err
    rng = OutputRange.read(r)
    if not (FOV_START <= rng.start_angle < rng.stop_angle <= FOV_STOP):
        return 4
    m.output_range = replace(rng, resolution=m.scan_config.resolution)
    return m._reply("sWA", "LMPoutputRange")


def _write_datacfg(m, c, t, r):
    if (err := _needs(3, c, WRITE_ACCESS_DENIED)) is not None:
        return err
    m.data_config = DataConfig.read(r)
    return m._reply("sWA", "LMDscandatacfg")


def _read_datacfg(m, c, t, r):
    return m._reply("sRA", "LMDscandatacfg", m.data_config.params())


def _poll_scan(m, c, t, r):
    # The device answers with the last scan even when not measuring (LMS4000 OI p.92).
    now = m._now()
    scan = m._last_scan or m.make_scan(now, now)
    m.telegram_counter = (m.telegram_counter + 1) & 0xFFFF
    return [encode_scandata(replace(scan, command_type="sRA", telegram_counter=m.telegram_counter), m.dialect)]


def _subscribe_scans(m, c, t, r):
    on = r.u8("event state")
    if on not in (0, 1):
        return 4
    c.subscribed = bool(on)
    return m._reply("sEA", "LMDscandata", [u8(on)])


def _subscribe_other(m, c, t, r):
    on = r.u8("event state")
    return m._reply("sEA", t.name, [u8(on)])


def _set_cola(m, c, t, r):
    if (err := _needs(3, c, WRITE_ACCESS_DENIED)) is not None:
        return err
    v = r.u8("dialect")
    if v not in (0, 1):
        return 4
    m.dialect = "cola-b" if v else "cola-a"  # takes effect for the next connection (§1.1)
    return m._reply("sWA", "EIHstCola")


def _read_string(value: str):
    def handler(m, c, t, r):
        return m._reply("sRA", t.name, [string(value)])

    return handler


def _read_location(m, c, t, r):
    return m._reply("sRA", "LocationName", [string(m.location_name)])


def _write_location(m, c, t, r):
    if (err := _needs(3, c, WRITE_ACCESS_DENIED)) is not None:
        return err
    name = r.string("location name")
    if len(name) > 16:
        return 4
    m.location_name = name
    return m._reply("sWA", "LocationName")


def _read_u32(value: int):
    def handler(m, c, t, r):
        return m._reply("sRA", t.name, [u32(value)])

    return handler


def _eewriteall(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    return m._reply("sAN", "mEEwriteall", [u8(1)])


def _setdatetime(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    for what in ("year",):
        r.u16(what)
    for what in ("month", "day", "hour", "minute", "second"):
        r.u8(what)
    r.u32("microseconds")
    return m._reply("sAN", "LSPsetdatetime", [u8(1)])


def _reboot(m, c, t, r):
    if (err := _needs(3, c)) is not None:
        return err
    m.measuring = True
    m.config_mode = False
    m._ready_at = m._now() + max(m.faults.startup_delay, 0.0)
    asyncio.get_running_loop().call_soon(m.drop_connections)
    return m._reply("sAN", "mSCreboot")


_HANDLERS = {
    ("sMN", "SetAccessMode"): _set_access_mode,
    ("sMN", "Run"): _run,
    ("sMN", "LMCstartmeas"): _startmeas,
    ("sMN", "LMCstopmeas"): _stopmeas,
    ("sMN", "LMCstandby"): _stopmeas,
    ("sMN", "mLMPsetscancfg"): _set_scancfg,
    ("sMN", "mEEwriteall"): _eewriteall,
    ("sMN", "LSPsetdatetime"): _setdatetime,
    ("sMN", "mSCreboot"): _reboot,
    ("sRN", "STlms"): _stlms,
    ("sRN", "SCdevicestate"): _devicestate,
    ("sRN", "LMPscancfg"): _read_scancfg,
    ("sRN", "LMPoutputRange"): _read_outputrange,
    ("sWN", "LMPoutputRange"): _write_outputrange,
    ("sRN", "LMDscandatacfg"): _read_datacfg,
    ("sWN", "LMDscandatacfg"): _write_datacfg,
    ("sRN", "LMDscandata"): _poll_scan,
    ("sEN", "LMDscandata"): _subscribe_scans,
    ("sEN", "LFErec"): _subscribe_other,
    ("sEN", "LIDoutputstate"): _subscribe_other,
    ("sEN", "LIDinputstate"): _subscribe_other,
    ("sWN", "EIHstCola"): _set_cola,
    ("sRN", "FirmwareVersion"): _read_string("V1.80.2  "),
    ("sRN", "DeviceIdent"): _read_string("LMS111-10100"),
    ("sRN", "LocationName"): _read_location,
    ("sWN", "LocationName"): _write_location,
    ("sRN", "ODoprh"): _read_u32(0x456),
    ("sRN", "ODpwrc"): _read_u32(0x3F),
}
