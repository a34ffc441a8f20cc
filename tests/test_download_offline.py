"""``autoint download`` without a network: one line that says so and names the URL, at once
(no five retries), and no ``.part`` file named that does not exist."""

from __future__ import annotations

import socket

import pytest

from autoint_cli.download import fetch
from autoint_cli.errors import UserError


def free_port() -> int:
    with socket.socket() as s:  # bound, then closed: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_refused_connection_says_unreachable_at_once(tmp_path):
    url = f"http://127.0.0.1:{free_port()}/nerf_example_data.zip"
    said = []
    with pytest.raises(UserError) as e:
        fetch(url, tmp_path / "a.zip.part", say=said.append)
    assert str(e.value).startswith(f"{url}: the network is unreachable (")
    assert "a.zip.part" not in str(e.value) and said == []  # no retries, no resume hint
    assert not (tmp_path / "a.zip.part").exists()


def test_unresolvable_host_says_unreachable(tmp_path, monkeypatch):
    def no_dns(*args, **kwargs):
        raise socket.gaierror(socket.EAI_AGAIN, "Temporary failure in name resolution")

    monkeypatch.setattr(socket, "getaddrinfo", no_dns)
    url = "https://example.invalid/x.zip"
    with pytest.raises(UserError, match=r"example\.invalid/x\.zip: the network is unreachable"):
        fetch(url, tmp_path / "x.zip.part", say=lambda _: None)
