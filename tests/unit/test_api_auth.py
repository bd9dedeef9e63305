"""The API's credentials: where the token comes from, and WebSocket tickets that are single-use
and expire."""

from __future__ import annotations

import pytest

from daemon.api.auth import Auth, resolve_token
from daemon.service.settings import ApiConfig


def test_the_token_comes_from_the_config_then_the_environment_then_chance(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SHOTCRETE_API_TOKEN", "from-env")
    assert resolve_token(ApiConfig(token="from-file")) == ("from-file", "daemon.toml")
    assert resolve_token(ApiConfig()) == ("from-env", "$SHOTCRETE_API_TOKEN")
    monkeypatch.delenv("SHOTCRETE_API_TOKEN")
    a, where = resolve_token(ApiConfig())
    b, _ = resolve_token(ApiConfig())
    assert where.startswith("random") and a != b and len(a) >= 24


def test_a_ticket_is_good_once_and_only_until_it_expires() -> None:
    now = [0.0]
    auth = Auth("t", ticket_s=60.0, clock=lambda: now[0])
    first = auth.issue_ticket()
    assert auth.take_ticket(first) and not auth.take_ticket(first)
    late = auth.issue_ticket()
    now[0] = 61.0
    assert not auth.take_ticket(late)
    assert not auth.take_ticket(None) and not auth.take_ticket("") and not auth.take_ticket("made-up")


def test_the_api_binds_to_loopback_unless_told_otherwise() -> None:
    with pytest.raises(ValueError, match="not loopback"):
        ApiConfig(host="0.0.0.0")
    assert ApiConfig(host="0.0.0.0", allow_remote=True).host == "0.0.0.0"
    assert ApiConfig(host="::1").host == "::1"
