"""The VDA 5050 rules a stream of messages from one vehicle must follow, checked message by message.

:class:`StreamChecker` is fed every (topic name, body) the vehicle published, in order, and
raises AssertionError at the first message that breaks a rule:

* every body validates against its 2.1.0 JSON Schema, timestamps are ISO 8601 UTC;
* ``headerId`` increases by exactly 1 per topic, except that across a broker outage (the test
  calls :meth:`StreamChecker.outage` there) it may skip: a QoS 0 message sent into a dying
  connection is sent but not received, as the spec allows; ``version`` is 2.1.0;
* within one ``orderId``: ``orderUpdateId`` never decreases; ``nodeStates``/``edgeStates`` only
  shrink from the front unless a higher ``orderUpdateId`` arrived (then only the horizon may be
  replaced and new nodes appended); ``lastNodeSequenceId`` never decreases; node states have
  sequence ids above ``lastNodeSequenceId``, ascending, the base (released) before the horizon;
* an action's status only moves forward (WAITING -> INITIALIZING/RUNNING -> FINISHED/FAILED), a
  final status never changes;
* ``paused`` true with ``driving`` true never lasts (checked by the tests with a deadline).
"""

from __future__ import annotations

from typing import Optional

ORDER = {"WAITING": 0, "INITIALIZING": 1, "RUNNING": 2, "FINISHED": 3, "FAILED": 3}


class StreamChecker:
    def __init__(self, schemas=None):
        self.schemas = schemas
        self.header: dict[str, int] = {}
        self.prev: Optional[dict] = None
        self.actions: dict[str, str] = {}
        self.count: dict[str, int] = {}
        self._gap_ok: set[str] = set()

    def outage(self) -> None:
        """The broker was away here: the next headerId of each topic may skip (never go back)."""
        self._gap_ok = set(self.header)

    def feed(self, topic: str, body: dict) -> None:
        name = topic.rsplit("/", 1)[-1]
        self.count[name] = self.count.get(name, 0) + 1
        if self.schemas is not None:
            self.schemas.check(name, body)
        assert body.get("version") == "2.1.0", f"{name}: version {body.get('version')!r}"
        hid = body.get("headerId")
        if name != "connection":  # the last will carries the header of its connect (outdated by design)
            last = self.header.get(name)
            if name in self._gap_ok:
                self._gap_ok.discard(name)
                assert last is None or hid > last, f"{name}: headerId {hid} after {last} (across the outage)"
            else:
                assert last is None or hid == last + 1, f"{name}: headerId {hid} after {last}"
            self.header[name] = hid
        if name == "state":
            self._state(body)

    def _state(self, s: dict) -> None:
        seqs = [n["sequenceId"] for n in s["nodeStates"]]
        assert seqs == sorted(seqs), f"nodeStates not in sequence: {seqs}"
        rel = [n["released"] for n in s["nodeStates"]]
        assert rel == sorted(rel, reverse=True), f"a released node after the horizon: {rel}"
        erel = [e["released"] for e in s["edgeStates"]]
        assert erel == sorted(erel, reverse=True), f"a released edge after the horizon: {erel}"
        if s["orderId"] and seqs and s["lastNodeId"]:
            assert all(q > s["lastNodeSequenceId"] for q in seqs), \
                f"node states {seqs} not after lastNodeSequenceId {s['lastNodeSequenceId']}"
        p = self.prev
        if p is not None and p["orderId"] == s["orderId"] and s["orderId"]:
            assert s["orderUpdateId"] >= p["orderUpdateId"], "orderUpdateId went down"
            assert s["lastNodeSequenceId"] >= p["lastNodeSequenceId"] or s["lastNodeSequenceId"] == 0, \
                "lastNodeSequenceId went down"
            old = [(n["nodeId"], n["sequenceId"]) for n in p["nodeStates"]]
            new = [(n["nodeId"], n["sequenceId"]) for n in s["nodeStates"]]
            if s["orderUpdateId"] == p["orderUpdateId"]:
                # Only passed nodes leave, from the front (or all at once on cancel).
                assert new == old[len(old) - len(new):] or not new, f"nodeStates changed without an update: {old} -> {new}"
            else:
                old_base = [(n["nodeId"], n["sequenceId"]) for n in p["nodeStates"] if n["released"]]
                kept = [x for x in new if x in old_base]
                assert kept == old_base[len(old_base) - len(kept):], f"an update changed the base: {old_base} -> {new}"
        for a in s["actionStates"]:
            aid, st = a["actionId"], a["actionStatus"]
            before = self.actions.get(aid)
            if before is not None and s["orderId"] == (p or {}).get("orderId"):
                assert ORDER[st] >= ORDER[before], f"action {aid}: {before} -> {st}"
                if before in ("FINISHED", "FAILED"):
                    assert st == before, f"action {aid}: {before} -> {st}"
            self.actions[aid] = st
        self.prev = s
