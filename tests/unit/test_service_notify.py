"""systemd notifications over the NOTIFY_SOCKET datagram: READY, WATCHDOG and STOPPING arrive;
outside systemd nothing is sent."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from daemon.service.notify import Notifier


def test_notifications_reach_the_socket(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(path)
        n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
        assert n.enabled and n.watchdog_s == 2.0
        assert n.ready("idle") and n.watchdog() and n.stopping("bye")
        got = [sock.recv(4096).decode() for _ in range(3)]
    assert got == ["READY=1\nSTATUS=idle", "WATCHDOG=1", "STOPPING=1\nSTATUS=bye"]


def test_the_watchdog_is_someone_elses_when_its_pid_differs() -> None:
    n = Notifier({"NOTIFY_SOCKET": "/nonexistent", "WATCHDOG_USEC": "2000000",
                  "WATCHDOG_PID": str(os.getpid() + 1)})
    assert n.watchdog_s is None
    assert not n.ready("x")  # an unreachable socket is not an error


def test_outside_systemd_nothing_is_sent() -> None:
    n = Notifier({})
    assert not n.enabled and not n.ready("idle") and n.watchdog_s is None


def test_an_abstract_socket_address_is_understood() -> None:
    assert Notifier({"NOTIFY_SOCKET": "@shotcrete/notify"}).address == "\0shotcrete/notify"
