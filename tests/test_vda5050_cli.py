"""`agv vda5050 send-order` / `watch` and `agv sim --vda5050`: bad input is one line and exit 2;
against a real broker the small master sends, follows and reports."""

from __future__ import annotations

import subprocess
import sys
import threading

from agv_runtime.cli import main
from agv_runtime.devtools.loopback import free_port
from tests.mqtt_broker import Broker, wait_until
from tests.test_vda5050_mqtt import LoopStandIn, config, hall  # noqa: F401 (fixture)


def one_line_error(capsys, argv, *words):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_bad_order_files_and_arguments_are_one_line_errors(tmp_path, capsys):
    one_line_error(capsys, ["vda5050", "send-order", str(tmp_path / "none.yaml")], "cannot read")
    f = tmp_path / "o.yaml"
    f.write_text("nodes: [dock]\nplaces: {}\n")
    one_line_error(capsys, ["vda5050", "send-order", str(f)], "nodes[0]", "'dock' is not in places")
    f.write_text("nodes:\n  - {x: 1}\n")
    one_line_error(capsys, ["vda5050", "send-order", str(f)], "nodes[0]", "needs x and y")
    f.write_text("nodes: [{x: 1, y: 2}]\nspeed: 3\n")
    one_line_error(capsys, ["vda5050", "send-order", str(f)], "speed: unknown key")
    f.write_text("nodes: [{x: 1, y: 2}, {x: 2, y: 2}]\nhorizon: 2\n")
    one_line_error(capsys, ["vda5050", "send-order", str(f)], "horizon")
    f.write_text("nodes: [{x: 1, y: 2}]\nmap_id: hall\nserial_number: r1\n")
    one_line_error(capsys, ["vda5050", "send-order", str(f), "--broker", f"127.0.0.1:{free_port()}"], "cannot connect")
    one_line_error(capsys, ["vda5050", "send-order", str(f), "--broker", "nohost"], "HOST:PORT")
    one_line_error(capsys, ["vda5050"], "send-order")
    one_line_error(capsys, ["sim", "--vda5050", "localhost"], "--vda5050", "HOST:PORT")
    one_line_error(capsys, ["sim", "--fast", "--vda5050", "127.0.0.1:1883"], "leave out --fast")
    one_line_error(capsys, ["sim", "--duration", "5"], "--duration")


def test_send_order_follows_the_vehicle_and_watch_prints_it(tmp_path, capsys, hall):  # noqa: F811
    grid, gp = hall
    broker = Broker(tmp_path / "b").start()
    try:
        with LoopStandIn(config(broker), grid, gp, tmp_path) as robot:
            assert wait_until(lambda: robot.transport.connected, 10.0)
            watch_out: list[int] = []
            w = threading.Thread(target=lambda: watch_out.append(main(
                ["vda5050", "watch", "--broker", broker.address, "--duration", "3"])))
            w.start()
            f = tmp_path / "o.yaml"
            f.write_text("serial_number: r7\nmap_id: hall\norder_id: cli-1\nplaces:\n  here: [2.0, 8.0]\nnodes: [here]\n")
            capsys.readouterr()
            assert main(["vda5050", "send-order", str(f), "--broker", broker.address, "--timeout", "20"]) == 0
            w.join(10)
            out = capsys.readouterr().out
            assert "sent order 'cli-1'" in out and "base done at node 'here'" in out
            assert "order='cli-1'/0 lastNode='here'" in out
            assert watch_out == [0] and "agv-runtime/r7 connection ONLINE" in out
            # A refused order: exit 1 with the vehicle's error.
            f.write_text("serial_number: r7\nmap_id: elsewhere\norder_id: cli-2\nnodes: [{x: 2.0, y: 8.0}]\n")
            assert main(["vda5050", "send-order", str(f), "--broker", broker.address, "--timeout", "20"]) == 1
            assert "order refused: orderError" in capsys.readouterr().out
    finally:
        broker.stop()


def test_agv_run_with_a_missing_credentials_file_is_a_one_line_startup_error(tmp_path, repo_root):
    # In its own process: `agv run` sets up logging on stderr, as it does for systemd.
    p = subprocess.run([sys.executable, "-m", "agv_runtime", "run", "--config", str(repo_root / "config" / "sim.yaml"),
                        "--set", "vda5050.enabled=true", "--set", f"vda5050.credentials_file={tmp_path / 'missing.yaml'}",
                        "--set", f"recorder.dir={tmp_path}", "--set", "telemetry.enabled=false", "--seconds", "3"],
                       capture_output=True, text=True, timeout=120)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert err[-1].startswith("agv run: vda5050.credentials_file: cannot read") and "missing.yaml" in err[-1]
