"""Where the viewer listens: ``--host`` and ``--port`` checked before viser starts (viser
itself would move to the next free port, or wait forever on a host it cannot bind)."""

from __future__ import annotations

import socket

from ..errors import UserError

DEFAULT_PORT = 7007  # nerfstudio's viewer port


def free_port(host: str, port: int, flag: str = "--port") -> int:
    """``port`` (0: any free one) once it is checked that ``host`` can listen on it; a
    `UserError` naming ``--host`` or ``flag`` (the port's option) otherwise.

    Example::

        free_port("127.0.0.1", 0)  # 43817
    """
    if not 0 <= port <= 65535:
        raise UserError(f"{flag} {port}: must be in 0..65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise UserError(f"--host {host}: cannot be resolved ({e})") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(address)
        except OSError as e:
            if e.errno == 98:  # EADDRINUSE
                raise UserError(f"{flag} {port}: already in use on {host}") from None
            raise UserError(f"--host {host}: cannot listen there ({e.strerror})") from None
        return s.getsockname()[1]
