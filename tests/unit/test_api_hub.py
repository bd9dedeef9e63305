"""The status hub: deltas that rebuild the status exactly, a latest-wins slot per client, and the
eviction of a client that does not take its updates."""

from __future__ import annotations

import asyncio
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.api.hub import Client, StatusHub, delta, merge

leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.text(max_size=3),
                 st.lists(st.integers(0, 3), max_size=3))
status = st.recursive(leaf, lambda children: st.dictionaries(st.sampled_from("abcd"), children,
                                                             max_size=4), max_leaves=12)
objects = st.dictionaries(st.sampled_from("abcdef"), status, max_size=6)


def _with_nulls(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``new`` as a client holds it: keys that disappeared (at any depth) are null."""
    out: dict[str, Any] = {k: None for k in old.keys() - new.keys()}
    for k, v in new.items():
        both = isinstance(v, dict) and isinstance(old.get(k), dict)
        out[k] = _with_nulls(old[k], v) if both else v
    return out


@settings(max_examples=300, deadline=None)
@given(objects, objects)
def test_a_delta_merged_onto_the_old_status_gives_the_new_one(old: dict[str, Any], new: dict[str, Any]) -> None:
    assert merge(old, delta(old, new)) == _with_nulls(old, new)


def test_only_what_changed_is_sent() -> None:
    old = {"state": "idle", "loop": {"ticks": 10, "missed": 0}, "joints": [1, 2], "job": None}
    new = {"state": "idle", "loop": {"ticks": 20, "missed": 0}, "joints": [1, 3], "job": None}
    assert delta(old, new) == {"loop": {"ticks": 20}, "joints": [1, 3]}
    assert delta(new, new) == {}


class FakeSocket:
    def __init__(self, stall: bool = False):
        self.sent: list[dict[str, Any]] = []
        self.stall = stall
        self.closed: tuple[int, str] | None = None

    async def send_json(self, msg: dict[str, Any]) -> None:
        if self.stall:
            await asyncio.sleep(3600)
        self.sent.append(msg)

    async def close(self, code: int, reason: str = "") -> None:
        self.closed = (code, reason)


async def test_a_client_gets_the_latest_status_not_a_backlog() -> None:
    ws = FakeSocket()
    c = Client(ws, send_timeout_s=1.0)  # type: ignore[arg-type]
    for k in range(5):
        c.offer({"n": k})
    pump = asyncio.create_task(c.pump())
    await asyncio.sleep(0.01)
    c.offer({"n": 9})
    await asyncio.sleep(0.01)
    pump.cancel()
    assert ws.sent == [{"type": "status", "status": {"n": 4}}, {"type": "delta", "changes": {"n": 9}}]
    assert c.dropped == 4


async def test_a_client_that_does_not_take_its_update_is_dropped() -> None:
    ws = FakeSocket(stall=True)
    c = Client(ws, send_timeout_s=0.05)  # type: ignore[arg-type]
    c.offer({"n": 1})
    await asyncio.wait_for(c.pump(), 2.0)  # returns: evicted, the service is never held up
    assert ws.sent == []


async def test_the_hub_refuses_clients_beyond_its_cap() -> None:
    hub = StatusHub(lambda: {"n": 1}, 10.0, 1.0, max_clients=0)
    ws = FakeSocket()
    await hub.serve(ws)  # type: ignore[arg-type]
    assert ws.closed is not None and ws.closed[0] == 1013 and ws.sent == []
