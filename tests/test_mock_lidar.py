"""The mock LMS111 speaks the protocol of lms111.md §2 (raw telegrams over TCP on 127.0.0.1)."""

from __future__ import annotations

import asyncio

import pytest

from agv_runtime.devtools.mock_lidar import MockLms111
from agv_runtime.drivers.lms111.commands import DataConfig, OutputRange, ScanConfig, login_params
from agv_runtime.drivers.lms111.framing import make_framer, wrap_frame
from agv_runtime.drivers.lms111.scandata import decode_scandata
from agv_runtime.drivers.lms111.telegram import build_telegram, parse_telegram
from agv_runtime.drivers.lms111.values import i32, u8, u16, u32

DIALECTS = ["cola-a", "cola-b"]


class Raw:
    """A bare protocol connection: send a request, return the next non-scan telegram."""

    def __init__(self, dialect):
        self.dialect = dialect
        self.framer = make_framer(dialect)
        self.queue: list[bytes] = []

    async def open(self, port):
        self.reader, self.writer = await asyncio.open_connection("127.0.0.1", port)
        return self

    async def send_raw(self, data: bytes):
        self.writer.write(data)
        await self.writer.drain()

    async def next(self, timeout=1.0, scans=False):
        while True:
            while self.queue:
                frame = self.queue.pop(0)
                tel = parse_telegram(frame, self.dialect)
                if (tel.name == "LMDscandata" and tel.kind == "sSN") != scans:
                    continue
                return frame, tel
            data = await asyncio.wait_for(self.reader.read(65536), timeout)
            assert data, "connection closed"
            self.queue += self.framer.feed(data)

    async def call(self, kind, name, params=()):
        await self.send_raw(build_telegram(kind, name, list(params), self.dialect))
        return (await self.next())[1]

    def close(self):
        self.writer.close()


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 10))


def test_cola_a_replies_are_byte_exact():
    async def main():
        async with MockLms111(dialect="cola-a") as mock:
            c = await Raw("cola-a").open(mock.port)
            await c.send_raw(b"\x02sMN SetAccessMode 03 F4724744\x03\x00")  # extra 0x00 after ETX is ignored
            assert (await c.next())[0] == b"\x02sAN SetAccessMode 1\x03"
            await c.send_raw(b"\x02sRN LMPscancfg\x03")
            assert (await c.next())[0] == b"\x02sRA LMPscancfg 1388 1 1388 FFF92230 225510\x03"
            await c.send_raw(b"\x02sMN LMCstartmeas\x03")
            assert (await c.next())[0] == b"\x02sAN LMCstartmeas 0\x03"
            await c.send_raw(b"\x02sRN STlms\x03")
            frame, _ = await c.next()
            assert frame.startswith(b"\x02sRA STlms 7 0 8 ") and frame.endswith(b" A 01.01.1970 0 0 0\x03")
            await c.send_raw(b"\x02sWN LMDscandatacfg 01 00 1 1 0 00 00 0 0 0 0 +1\x03")
            assert (await c.next())[0] == b"\x02sWA LMDscandatacfg\x03"
            await c.send_raw(b"\x02sWN LMDscandatacfg 01 00 1 1 0 00 00 0 0 0\x03")  # 10 parameters (NS)
            assert (await c.next())[0] == b"\x02sFA 8\x03"
            await c.send_raw(b"\x02sMN mLMPsetscancfg +2500 +1 +2500 -450000 +2250000\x03")
            assert (await c.next())[0] == b"\x02sAN mLMPsetscancfg 0 9C4 1 9C4 FFF92230 225510\x03"
            await c.send_raw(b"\x02sMN mLMPsetscancfg +3000 +1 +2500 -450000 +2250000\x03")
            assert (await c.next())[0].startswith(b"\x02sAN mLMPsetscancfg 1 ")
            await c.send_raw(b"\x02sMN mLMPsetscancfg +3000 +1 +1000 -450000 +2250000\x03")
            assert (await c.next())[0].startswith(b"\x02sAN mLMPsetscancfg 3 ")
            await c.send_raw(b"\x02sMN mLMPsetscancfg +2500 +1 +2500 -900000 +2250000\x03")
            assert (await c.next())[0].startswith(b"\x02sAN mLMPsetscancfg 4 ")
            await c.send_raw(b"\x02sMN Run\x03")
            assert (await c.next())[0] == b"\x02sAN Run 1\x03"
            await c.send_raw(b"\x02sEN LMDscandata 1\x03")
            assert (await c.next())[0] == b"\x02sEA LMDscandata 1\x03"
            frame, _ = await c.next(scans=True)
            s = decode_scandata(frame, "cola-a")
            assert s.scan_frequency == 2500 and s.channel("DIST1").count == 1081 and s.channel("RSSI1").bits == 16
            await c.send_raw(b"\x02sEN LMDscandata 0\x03")
            assert (await c.next())[0] == b"\x02sEA LMDscandata 0\x03"
            await c.send_raw(b"\x02sRN Nonsense\x03")
            assert (await c.next())[0] == b"\x02sFA 3\x03"
            await c.send_raw(b"\x02sMN mNonsense\x03")
            assert (await c.next())[0] == b"\x02sFA 2\x03"
            await c.send_raw(b"\x02sRN LocationName\x03")
            assert (await c.next())[0] == b"\x02sRA LocationName B not defined\x03"
            await c.send_raw(b"\x02sMN SetAccessMode 03 12345678\x03")
            assert (await c.next())[0] == b"\x02sAN SetAccessMode 0\x03"
            c.close()

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_access_levels(dialect):
    async def main():
        async with MockLms111(dialect=dialect) as mock:
            c = await Raw(dialect).open(mock.port)
            for kind, name, params, code in (
                ("sMN", "LMCstartmeas", (), 1),
                ("sMN", "mLMPsetscancfg", ScanConfig().params(), 1),
                ("sWN", "LMDscandatacfg", DataConfig().params(), 10),
            ):
                tel = await c.call(kind, name, params)
                assert tel.kind == "sFA" and tel.error_code == code
            for level in (2, 4):
                tel = await c.call("sMN", "SetAccessMode", login_params(level))
                assert tel.reader().u8() == 1
            tel = await c.call("sRN", "SCdevicestate")
            assert tel.reader().u8() == 0  # busy / logged in
            tel = await c.call("sMN", "LMCstartmeas")
            assert tel.kind == "sAN" and tel.reader().u8() == 0
            tel = await c.call("sMN", "Run")
            assert tel.reader().u8() == 1
            assert (await c.call("sRN", "SCdevicestate")).reader().u8() == 1
            tel = await c.call("sMN", "LMCstartmeas")
            assert tel.error_code == 1  # Run logged out
            c.close()

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_output_range_rssi8_and_polled_scan(dialect):
    async def main():
        async with MockLms111(dialect=dialect) as mock:
            c = await Raw(dialect).open(mock.port)
            await c.call("sMN", "SetAccessMode", login_params())
            tel = await c.call("sWN", "LMPoutputRange", OutputRange(1, 5000, 0, 1800000).params())
            assert (tel.kind, tel.name) == ("sWA", "LMPoutputRange")
            assert OutputRange.read((await c.call("sRN", "LMPoutputRange")).reader()) == OutputRange(1, 5000, 0, 1800000)
            cfg = DataConfig(remission=True, remission_16bit=False, device_name=True, time=False)
            await c.call("sWN", "LMDscandatacfg", cfg.params())
            assert DataConfig.read((await c.call("sRN", "LMDscandatacfg")).reader()) == cfg
            await c.call("sMN", "Run")
            await c.send_raw(build_telegram("sRN", "LMDscandata", (), dialect))
            frame, tel = await c.next()
            s = decode_scandata(frame, dialect)
            assert s.command_type == "sRA"
            d = s.channel("DIST1")
            assert (d.start_angle, d.angle_step, d.count) == (0, 5000, 361)
            assert s.channels8[0].content == "RSSI1" and s.channels8[0].bits == 8
            assert s.device_name == "not defined" and s.device_time is None
            c.close()

    run(main())


def test_wrong_dialect_gets_no_answer():
    async def main():
        async with MockLms111(dialect="cola-a") as a, MockLms111(dialect="cola-b") as b:
            ca = await Raw("cola-a").open(a.port)
            await ca.send_raw(build_telegram("sMN", "SetAccessMode", login_params(), "cola-b"))
            with pytest.raises(asyncio.TimeoutError):
                await ca.next(timeout=0.3)
            cb = await Raw("cola-b").open(b.port)
            await cb.send_raw(build_telegram("sMN", "SetAccessMode", login_params(), "cola-a"))
            with pytest.raises(asyncio.TimeoutError):
                await cb.next(timeout=0.3)
            assert a.stats.commands == 0 and b.stats.commands == 0
            # binary parameters inside a CoLa A frame: sFA 11 (0x11 = invalid character, sick_scan_xd #128)
            # (0x03 itself would be an ETX and end the telegram early)
            await ca.send_raw(wrap_frame(b"sMN SetAccessMode \x04\xf4rGD", "cola-a"))
            assert (await ca.next())[0] == b"\x02sFA 11\x03"
            ca.close()
            cb.close()

    run(main())


def test_cola_b_error_form_and_trailing_space():
    async def main():
        async with MockLms111(dialect="cola-b") as mock:
            c = await Raw("cola-b").open(mock.port)
            await c.send_raw(build_telegram("sMN", "mLMPsetscancfg", [u32(5000), u16(1)], "cola-b"))
            frame, tel = await c.next()
            assert frame == wrap_frame(b"sFA\x00\x01", "cola-b")  # not logged in
            await c.call("sMN", "SetAccessMode", login_params())
            await c.send_raw(build_telegram("sMN", "mLMPsetscancfg", [u32(5000), u16(1)], "cola-b"))
            frame, tel = await c.next()
            assert frame == wrap_frame(b"sFA\x00\x08", "cola-b")  # too few parameters (sick_scan_xd #39)
            await c.send_raw(build_telegram("sWN", "EIHstCola", [u8(1)], "cola-b"))
            assert (await c.next())[0] == wrap_frame(b"sWA EIHstCola ", "cola-b")
            tel = await c.call("sMN", "mLMPsetscancfg", [u32(5000), u16(1), u32(2500), i32(-450000), i32(2250000)])
            assert tel.reader().u8() == 0
            c.close()

    run(main())
