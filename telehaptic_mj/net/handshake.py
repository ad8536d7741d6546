"""The link's handshake: the hellos over UDP, each side's socket connected to its peer's
address, and in lockstep the TCP stream beside it.

* :func:`handshake` — exchange hellos (role, rate, configuration digest, nonce, step);
* :func:`listen_stream`, :func:`open_stream` — the lockstep stream (the slave listens on
  TCP at its UDP address, the master connects);
* :func:`reopen` — a slave's UDP socket, unconnected again, to hear a restarted master;
* :func:`send` — one datagram on the connected socket.
"""

from __future__ import annotations

import select
import socket
import time

from telehaptic_mj.errors import HandshakeRefused, OptionError, PeerLost
from telehaptic_mj.net import packet as pk

HANDSHAKE_TIMEOUT = 20.0
"""[s] How long a side waits for its peer's hello (the peer may still be compiling)."""


def handshake(sock: socket.socket, role: str, hello: bytes, digest: bytes,
               peer: tuple[str, int] | None, reader: pk.Reader,
               option_names: tuple[str, ...] = ()) -> tuple[tuple[str, int], pk.Hello]:
    """Exchange hellos; the peer's address and its hello. The master's socket is
    connected to the slave's address before it starts, the slave's to the address of the
    first master hello that authenticates (so the kernel drops datagrams from any other).
    A different digest is refused in one line, naming the options (``option_names``, in
    the order of the hellos' marks) whose marks differ."""
    ours = pk.HELLO_BODY.unpack_from(hello, pk.HEADER.size)[4]
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT
    sock.settimeout(0.05)
    other = "slave" if role == "master" else "master"
    if peer is not None:
        sock.connect(peer)
    while time.monotonic() < deadline:
        if peer is not None:
            send(sock, hello)
        try:
            data, addr = sock.recvfrom(2048)
        except TimeoutError:
            continue
        except OSError:  # loopback: the slave's port is not open yet (an ICMP error)
            time.sleep(0.05)
            continue
        reader.hello_seen = None
        reader.feed(data, 0.0)
        h = reader.hello_seen
        if h is None or h.role != other:
            continue
        if peer is None:
            peer = addr
            sock.connect(peer)
            send(sock, hello)
        if h.digest != digest or h.rate != 1000:
            names = pk.differing(option_names, ours, h.marks) if option_names else []
            what = (f"the {other}'s {', '.join(names)} "
                    f"{'differs' if len(names) == 1 else 'differ'} from this side's"
                    if names else f"the {other} runs a different configuration (model, "
                    "curve, rate, coupling or channel)")
            raise HandshakeRefused(f"handshake refused: {what}; start both sides with the "
                                   "same options")
        if role == "master":
            send(sock, hello)  # the slave may have missed our first ones
        return peer, h
    why = ""
    if reader.counts.unauthenticated:
        why = (f" ({reader.counts.unauthenticated} packets failed authentication: the sides' "
               "--key-file differ)")
    raise PeerLost(f"no hello from the {other} within {HANDSHAKE_TIMEOUT:g} s{why}")


def listen_stream(sock: socket.socket) -> socket.socket:
    """The slave's stream listener on its UDP socket's address (TCP, the same port)."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind(sock.getsockname())
    except OSError as exc:
        listener.close()
        raise OptionError(f"the lockstep stream: cannot listen on TCP "
                          f"{sock.getsockname()[0]}:{sock.getsockname()[1]} ({exc.strerror})"
                          ) from None
    listener.listen(1)
    return listener


def open_stream(role: str, listener: socket.socket | None, sock: socket.socket,
                 peer: tuple[str, int], hello: bytes, reader: pk.Reader) -> socket.socket:
    """The lockstep stream once the hellos agree: the master connects to the slave's
    address; the slave accepts a connection from the host its hello came from only, and
    answers the master's hellos meanwhile (its own may have been lost)."""
    deadline = time.monotonic() + HANDSHAKE_TIMEOUT
    while time.monotonic() < deadline:
        if role == "master":
            try:
                return socket.create_connection(peer, timeout=1.0)
            except OSError:
                time.sleep(0.05)
                continue
        assert listener is not None
        ready, _, _ = select.select([listener, sock], [], [], 0.05)
        if sock in ready:
            try:
                data = sock.recv(2048)
            except OSError:
                data = b""
            reader.hello_seen = None
            reader.feed(data, 0.0)
            if reader.hello_seen is not None and reader.hello_seen.role == "master":
                send(sock, hello)
        if listener in ready:
            conn, addr = listener.accept()
            if addr[0] == peer[0]:
                return conn
            conn.close()  # not the host that said hello
    other = "slave" if role == "master" else "master"
    raise PeerLost(f"the {other} agreed in the handshake but its lockstep stream (TCP "
                   f"{peer[0]}:{peer[1]}) did not open within {HANDSHAKE_TIMEOUT:g} s")


def reopen(sock: socket.socket) -> socket.socket:
    """A new UDP socket on ``sock``'s address, not connected (``sock`` is closed): a
    restarted peer's hellos come from another port."""
    local = sock.getsockname()
    sock.close()
    fresh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fresh.bind(local)
    return fresh


def send(sock: socket.socket, data: bytes | memoryview) -> None:
    """Send one datagram on the connected socket; a peer that is gone (an ICMP error on
    loopback) is the silence detector's business, not an exception."""
    try:
        sock.send(data)
    except OSError:
        pass
