"""`agv vda5050 send-order FILE.yaml` and `agv vda5050 watch`: a small VDA 5050 master on MQTT.

``send-order`` reads an order file (nodes by name or coordinates, an optional horizon), sends it
to the vehicle and prints the vehicle's state transitions until the order is done, refused, or
``--timeout``; exit 0 done, 1 refused / not done in time, 2 bad input or no broker.
``watch`` prints the vehicles' connection and state messages (one line each, or ``--json``).

The order file (YAML)::

    broker: 127.0.0.1:1883          # or --broker
    serial_number: sim1             # the vehicle (topic level); manufacturer, interface_name optional
    map_id: warehouse
    order_id: demo-1                # default: generated; order_update_id: 0
    horizon: 1                      # the last N nodes are sent unreleased
    max_speed: 0.5                  # m/s, every edge (optional)
    places:                         # names usable in nodes
      dock: [2.0, 7.8]
      aisle: [14.5, 15.6, 1.57]     # x, y and optional theta (rad)
    nodes:
      - dock                        # a place name
      - {id: n1, x: 2.0, y: 15.6}   # or coordinates; theta, deviation_xy, deviation_theta optional
      - aisle
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Optional

from agv_runtime.cli import CliError
from agv_runtime.fleet.vda5050.builders import Identity
from agv_runtime.fleet.vda5050.master import MasterClient, NodeSpec, VehicleSeen, errors_of


def _more_states_than(n: int, seen: VehicleSeen) -> bool:
    return len(seen.states) > n


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="vda_command", metavar="{send-order,watch}")
    p = sub.add_parser("send-order", help="send an order file to a vehicle and print its state transitions")
    p.add_argument("file", metavar="FILE.yaml")
    p.add_argument("--broker", metavar="HOST:PORT", help="MQTT broker (default: the file's broker, else 127.0.0.1:1883)")
    p.add_argument("--serial", metavar="SN", help="the vehicle's serial number (default: the file's serial_number)")
    p.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds (default 600)")
    p.add_argument("--no-wait", action="store_true", help="send and exit at once")
    p.add_argument("--json", action="store_true", help="print each state transition as one JSON object")
    w = sub.add_parser("watch", help="print the vehicles' connection and state messages")
    w.add_argument("--broker", metavar="HOST:PORT", default="127.0.0.1:1883")
    w.add_argument("--serial", metavar="SN", help="only this vehicle (default: every vehicle on the interface)")
    w.add_argument("--manufacturer", default="agv-runtime")
    w.add_argument("--interface-name", default="uagv")
    w.add_argument("--major-version", default="v2")
    w.add_argument("--duration", type=float, help="stop after this many seconds")
    w.add_argument("--json", action="store_true", help="print each message as received (one JSON object per line)")


def _broker(text: str) -> tuple[str, int]:
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CliError(f"expected the broker as HOST:PORT, got {text!r}")
    return host, int(port)


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CliError(f"{where}: expected a number, got {v!r}")
    return float(v)


def load_order_file(path: Path) -> dict:
    """The parsed order file: {'nodes': [NodeSpec], ...}; CliError naming the key otherwise."""
    import yaml

    from agv_runtime.textfile import TextFileError, read_text, yaml_error_line

    try:
        data = yaml.safe_load(read_text(path, str(path)))
    except TextFileError as exc:
        raise CliError(str(exc)) from None
    except yaml.YAMLError as exc:
        raise CliError(f"{path}: {yaml_error_line(exc)}") from None
    if not isinstance(data, dict):
        raise CliError(f"{path}: the top level must be a mapping")
    known = {"broker", "serial_number", "manufacturer", "interface_name", "major_version", "map_id", "order_id",
             "order_update_id", "horizon", "max_speed", "places", "nodes", "first_sequence_id"}
    for k in data:
        if k not in known:
            raise CliError(f"{path}: {k}: unknown key (known: {', '.join(sorted(known))})")
    places = data.get("places") or {}
    if not isinstance(places, dict):
        raise CliError(f"{path}: places: expected a mapping name -> [x, y(, theta)]")
    raw_nodes = data.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise CliError(f"{path}: nodes: expected a non-empty list")
    speed = data.get("max_speed")
    if speed is not None:
        speed = _num(speed, f"{path}: max_speed")
    nodes = []
    for k, item in enumerate(raw_nodes):
        where = f"{path}: nodes[{k}]"
        if isinstance(item, str):
            if item not in places:
                raise CliError(f"{where}: {item!r} is not in places (known: {', '.join(sorted(places)) or 'none'})")
            pl = places[item]
            if not isinstance(pl, list) or len(pl) not in (2, 3):
                raise CliError(f"{path}: places.{item}: expected [x, y] or [x, y, theta]")
            xs = [_num(v, f"{path}: places.{item}") for v in pl]
            nodes.append(NodeSpec(item, xs[0], xs[1], xs[2] if len(xs) == 3 else None, max_speed=speed))
        elif isinstance(item, dict):
            for key in item:
                if key not in ("id", "x", "y", "theta", "deviation_xy", "deviation_theta", "max_speed"):
                    raise CliError(f"{where}.{key}: unknown key")
            if "x" not in item or "y" not in item:
                raise CliError(f"{where}: needs x and y (m)")
            nid = item.get("id", f"n{k}")
            if not isinstance(nid, str) or not nid:
                raise CliError(f"{where}.id: expected a non-empty string")
            opt: dict[str, Optional[float]] = {
                n: _num(item[n], f"{where}.{n}") for n in ("theta", "deviation_xy", "deviation_theta", "max_speed")
                if item.get(n) is not None}
            opt.setdefault("max_speed", speed)
            nodes.append(NodeSpec(nid, _num(item["x"], f"{where}.x"), _num(item["y"], f"{where}.y"),
                                  opt.get("theta"), opt.get("deviation_xy"), opt.get("deviation_theta"),
                                  max_speed=opt["max_speed"]))
        else:
            raise CliError(f"{where}: expected a place name or a mapping with x, y")
    horizon = data.get("horizon", 0)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or not 0 <= horizon < len(nodes):
        raise CliError(f"{path}: horizon: expected an integer 0 .. {len(nodes) - 1}, got {horizon!r}")
    for key in ("serial_number", "manufacturer", "interface_name", "major_version", "map_id", "order_id"):
        if key in data and not isinstance(data[key], str):
            raise CliError(f"{path}: {key}: expected a string")
    uid = data.get("order_update_id", 0)
    if isinstance(uid, bool) or not isinstance(uid, int) or uid < 0:
        raise CliError(f"{path}: order_update_id: expected an integer >= 0")
    out = dict(data)
    out["nodes"] = nodes
    out["horizon"] = horizon
    out["order_update_id"] = uid
    return out


def _transition_key(s: dict) -> tuple:
    return (s.get("orderId"), s.get("orderUpdateId"), s.get("lastNodeId"), len(s.get("nodeStates", ())),
            s.get("driving"), s.get("paused"), s.get("newBaseRequest"),
            tuple((e.get("errorType"), e.get("errorDescription")) for e in s.get("errors", ())),
            tuple((a.get("actionId"), a.get("actionStatus")) for a in s.get("actionStates", ())))


def _line(s: dict) -> str:
    pos = s.get("agvPosition") or {}
    errs = ", ".join(f"{e['errorType']}: {e.get('errorDescription', '')}" for e in s.get("errors", ())) or "none"
    where = f"({pos.get('x', float('nan')):.2f}, {pos.get('y', float('nan')):.2f})" if pos else "(unknown)"
    return (f"{s.get('timestamp', '')} order={s.get('orderId')!r}/{s.get('orderUpdateId')} "
            f"lastNode={s.get('lastNodeId')!r} left={len(s.get('nodeStates', ()))} at={where} "
            f"driving={s.get('driving')} paused={s.get('paused')} errors={errs}")


def _refers_to(error: dict, order_id: str, update_id: int) -> bool:
    refs = {r.get("referenceKey"): r.get("referenceValue") for r in error.get("errorReferences", ())}
    return refs.get("orderId") == order_id and refs.get("orderUpdateId") == str(update_id)


def _send_order(args) -> int:
    spec = load_order_file(Path(args.file))
    host, port = _broker(args.broker or spec.get("broker") or "127.0.0.1:1883")
    serial = args.serial or spec.get("serial_number")
    if not serial:
        raise CliError("which vehicle? give serial_number in the file or --serial")
    ident = Identity(spec.get("interface_name", "uagv"), spec.get("major_version", "v2"),
                     spec.get("manufacturer", "agv-runtime"), serial)
    order_id = spec.get("order_id") or f"order-{uuid.uuid4().hex[:8]}"
    map_id = spec.get("map_id")
    if not map_id:
        raise CliError("map_id: the map the node positions are on (the vehicle's map file stem) is required")
    try:
        master = MasterClient(host, port, ident).connect()
    except ConnectionError as exc:
        raise CliError(str(exc)) from None
    try:
        # An order to a vehicle that is not listening is lost (QoS 0): wait until it is ONLINE
        # and reports a position.
        ready = master.wait_for(lambda s: s.connection is not None and s.connection.get("connectionState") == "ONLINE"
                                and s.state is not None and s.state.get("agvPosition") is not None,
                                min(args.timeout, 30.0))
        if not ready:
            print(f"vehicle {serial!r} is not online on {host}:{port} (no ONLINE connection and state with a position)",
                  file=sys.stderr)
            return 2
        msg = master.send_order(order_id, spec["order_update_id"], spec["nodes"], map_id, spec["horizon"],
                                spec.get("first_sequence_id", 0))
        print(f"sent order {order_id!r} update {msg['orderUpdateId']} ({len(msg['nodes'])} nodes, "
              f"horizon {spec['horizon']}) to {ident.topic('order')}", flush=True)
        if args.no_wait:
            return 0
        base_last = msg["nodes"][len(msg["nodes"]) - 1 - spec["horizon"]]
        end = time.monotonic() + args.timeout
        last_key = None
        seen = 0
        while time.monotonic() < end:
            master.wait_for(functools.partial(_more_states_than, seen), min(1.0, max(0.0, end - time.monotonic())))
            states = list(master.seen.states)
            for s in states[seen:]:
                key = _transition_key(s)
                if key != last_key:
                    last_key = key
                    print(json.dumps(s) if args.json else _line(s), flush=True)
                refused = [e for e in errors_of(s) if _refers_to(e, order_id, msg["orderUpdateId"])]
                if refused:
                    print(f"order refused: {refused[0]['errorType']}: {refused[0].get('errorDescription', '')}")
                    return 1
                if (s.get("orderId") == order_id and s.get("lastNodeId") == base_last["nodeId"]
                        and s.get("lastNodeSequenceId") == base_last["sequenceId"]
                        and not any(n.get("released") for n in s.get("nodeStates", ())) and not s.get("driving")):
                    print(f"order {order_id!r}: base done at node {base_last['nodeId']!r}"
                          + (" (waiting for an update of the horizon)" if spec["horizon"] else ""))
                    return 0
            seen = len(states)
        print(f"order {order_id!r} not done within {args.timeout:g} s")
        return 1
    finally:
        master.close()


def _watch(args) -> int:
    host, port = _broker(args.broker)
    ident = Identity(args.interface_name, args.major_version, args.manufacturer, args.serial or "+")
    last: dict[str, tuple] = {}

    def on_message(name: str, body: dict) -> None:
        who = f"{body.get('manufacturer')}/{body.get('serialNumber')}"
        if args.json:
            print(json.dumps({"topic": name, **body}), flush=True)
        elif name == "connection":
            print(f"{body.get('timestamp', '')} {who} connection {body.get('connectionState')}", flush=True)
        elif name == "state":
            key = _transition_key(body)
            if last.get(who) != key:
                last[who] = key
                print(f"{who} {_line(body)}", flush=True)

    try:
        master = MasterClient(host, port, ident, on_message=on_message, keep_states=10,
                              wildcard=args.serial is None).connect()
    except ConnectionError as exc:
        raise CliError(str(exc)) from None
    try:
        end = None if args.duration is None else time.monotonic() + args.duration
        while end is None or time.monotonic() < end:
            time.sleep(0.2 if end is None else max(0.0, min(0.2, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        master.close()
    return 0


def run(args: argparse.Namespace) -> int:
    if args.vda_command == "send-order":
        return _send_order(args)
    if args.vda_command == "watch":
        return _watch(args)
    raise CliError("expected a subcommand: send-order FILE.yaml, or watch")


def main() -> None:  # pragma: no cover - python -m convenience
    from agv_runtime.cli import main as agv_main

    sys.exit(agv_main(["vda5050", *sys.argv[1:]]))
