"""Links to a rig, chosen by URL.  Every wait has a timeout.

More: docs/internals.md, section ``vrtcosim.hil.transport``.
"""
from __future__ import annotations

import errno
import os
import select
import socket
import time
from typing import List, Optional, Tuple
from urllib.parse import parse_qs, urlsplit

from vrtcosim.errors import VrtcosimError
from vrtcosim.hil.protocol import MAX_FRAME, Frame, FrameDecoder, ProtocolError, decode


class LinkError(VrtcosimError, ConnectionError):
    """The link is unusable (refused, closed, device gone)."""


def _hostport(url: str, parts) -> Tuple[str, int]:
    host = parts.hostname
    try:
        port = parts.port
    except ValueError:
        port = None
    if not host or port is None:
        raise ValueError(f"URL {url!r} must look like {parts.scheme}://HOST:PORT")
    return host, port


class Link:
    url: str = ""
    corrupted: int = 0

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def recv(self, timeout_s: float) -> Optional[Frame]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def fileno(self) -> int:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# ---------------------------------------------------------------- datagrams
class UdpLink(Link):
    """One frame per datagram.  ``peer=None``: a server socket replying to the last sender."""

    def __init__(self, sock: socket.socket, peer: Optional[Tuple[str, int]], url: str, connected: bool):
        self.sock = sock
        self.peer = peer
        self.url = url
        self._connected = connected
        self.corrupted = 0
        self.last_addr: Optional[Tuple[str, int]] = None
        self.sock.setblocking(False)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> None:
        try:
            if self._connected:
                self.sock.send(data)
            else:
                addr = self.peer or self.last_addr
                if addr is None:
                    return
                self.sock.sendto(data, addr)
        except ConnectionRefusedError:
            raise LinkError(f"{self.url}: connection refused (nothing listening there)") from None
        except BlockingIOError:  # socket buffer full: the datagram is lost, as on a real link
            pass
        except OSError as e:
            raise LinkError(f"{self.url}: send failed: {e}") from None

    def send_to(self, data: bytes, addr) -> None:
        """A datagram to ``addr`` (the rig answering a peer that is not its session's)."""
        try:
            self.sock.sendto(data, addr)
        except (BlockingIOError, ConnectionRefusedError):
            pass
        except OSError as e:
            raise LinkError(f"{self.url}: send to {addr} failed: {e}") from None

    #: undecodable datagrams handled per recv() call before it returns (a flood cannot starve the caller)
    GARBAGE_PER_CALL = 64

    def recv(self, timeout_s: float) -> Optional[Frame]:
        deadline = time.perf_counter() + max(0.0, timeout_s)
        garbage = 0
        while True:
            if garbage >= self.GARBAGE_PER_CALL:
                return None
            try:
                data, addr = self.sock.recvfrom(MAX_FRAME)
            except BlockingIOError:
                rem = deadline - time.perf_counter()
                if rem <= 0:
                    return None
                r, _, _ = select.select([self.sock], [], [], rem)
                if not r:
                    return None
                continue
            except ConnectionRefusedError:
                raise LinkError(f"{self.url}: connection refused (the rig is not listening)") from None
            except OSError as e:
                raise LinkError(f"{self.url}: receive failed: {e}") from None
            try:
                frame = decode(data)
            except ProtocolError:
                self.corrupted += 1
                garbage += 1
                continue
            self.last_addr = addr
            return frame

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


# ------------------------------------------------------------------ streams
class StreamLink(Link):
    """Frames back to back on a byte stream (pyserial object, TCP socket or pty fd)."""

    def __init__(self, url: str, *, serial_obj=None, sock: Optional[socket.socket] = None, fd: Optional[int] = None):
        self.url = url
        self._ser = serial_obj
        self._sock = sock
        self._fd = fd
        self._dec = FrameDecoder()
        self._ready: List[Frame] = []
        self._ser_fd = None
        self._ser_timeout = None
        if sock is not None:
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if serial_obj is not None:
            try:  # POSIX ports and socket:// have a descriptor: wait with select, read without blocking
                self._ser_fd = serial_obj.fileno()
                serial_obj.timeout = 0
            except Exception:  # noqa: BLE001 - loop:// and friends: use pyserial's own timeout
                self._ser_fd = None

    @property
    def corrupted(self) -> int:
        return self._dec.corrupted

    @property
    def skipped_bytes(self) -> int:
        return self._dec.skipped_bytes

    def fileno(self) -> int:
        if self._sock is not None:
            return self._sock.fileno()
        if self._fd is not None:
            return self._fd
        return self._ser.fileno()

    def send(self, data: bytes) -> None:
        try:
            if self._sock is not None:
                self._sock.sendall(data)
            elif self._fd is not None:
                view = memoryview(data)
                while view:
                    n = os.write(self._fd, view)
                    view = view[n:]
            else:
                self._ser.write(data)
        except (BrokenPipeError, ConnectionResetError) as e:
            raise LinkError(f"{self.url}: the other end closed the link ({e})") from None
        except Exception as e:  # noqa: BLE001 - serial.SerialException, OSError
            raise LinkError(f"{self.url}: write failed: {e}") from None

    def _read_some(self, timeout_s: float) -> bytes:
        """Whatever bytes arrive within timeout_s (b'' on timeout); LinkError on EOF."""
        if self._ser is not None:
            try:
                if self._ser_fd is not None:
                    r, _, _ = select.select([self._ser_fd], [], [], max(0.0, timeout_s))
                    if not r:
                        return b""
                    data = self._ser.read(65536)
                    if not data:
                        raise LinkError(f"{self.url}: the other end closed the link")
                    return data
                t = round(max(0.0, timeout_s), 4)
                if t != self._ser_timeout:  # setting it reconfigures the port: only when it changes
                    self._ser.timeout = t
                    self._ser_timeout = t
                first = self._ser.read(1)
                if not first:
                    return b""
                n = self._ser.in_waiting
                return first + (self._ser.read(n) if n else b"")
            except LinkError:
                raise
            except Exception as e:  # noqa: BLE001
                raise LinkError(f"{self.url}: read failed: {e}") from None
        fd = self.fileno()
        r, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        if not r:
            return b""
        try:
            data = self._sock.recv(65536) if self._sock is not None else os.read(fd, 65536)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:  # pty whose other side was closed
                raise LinkError(f"{self.url}: the other end closed the link") from None
            raise LinkError(f"{self.url}: read failed: {e}") from None
        if not data:
            raise LinkError(f"{self.url}: the other end closed the link")
        return data

    def recv(self, timeout_s: float) -> Optional[Frame]:
        if self._ready:
            return self._ready.pop(0)
        deadline = time.perf_counter() + max(0.0, timeout_s)
        while True:
            rem = deadline - time.perf_counter()
            data = self._read_some(max(0.0, rem))
            if data:
                self._ready.extend(self._dec.feed(data))
                if self._ready:
                    return self._ready.pop(0)
            if rem <= 0:
                return None

    def close(self) -> None:
        for closer in (getattr(self._ser, "close", None), getattr(self._sock, "close", None)):
            if closer:
                try:
                    closer()
                except OSError:  # already closed by the peer
                    pass
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = None


def _serial_kwargs(url: str, query: dict) -> dict:
    kw = {}
    conv = {"baudrate": int, "bytesize": int, "parity": str, "stopbits": float, "rtscts": lambda s: s not in ("0", "false", "no"),
            "xonxoff": lambda s: s not in ("0", "false", "no"), "dsrdtr": lambda s: s not in ("0", "false", "no")}
    for k, v in query.items():
        if k not in conv:
            raise ValueError(f"URL {url!r}: unknown serial option {k!r} (known: {', '.join(conv)})")
        try:
            kw[k] = conv[k](v[-1])
        except ValueError:
            raise ValueError(f"URL {url!r}: bad value {v[-1]!r} for {k}") from None
    if "stopbits" in kw and kw["stopbits"] in (1.0, 2.0):
        kw["stopbits"] = int(kw["stopbits"])
    return kw


def open_link(url: str, timeout_s: float = 2.0) -> Link:
    """Master side: connect to a rig at ``url`` (see the module docstring)."""
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"rig URL {url!r} must look like udp://HOST:PORT, serial:///dev/ttyUSB0?baudrate=115200, "
                         "socket://HOST:PORT or loop://")
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "udp":
        host, port = _hostport(url, parts)
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
            fam, _, _, _, addr = infos[0]
            s = socket.socket(fam, socket.SOCK_DGRAM)
            s.connect(addr)
        except OSError as e:
            raise LinkError(f"{url}: cannot reach the rig: {e}") from None
        return UdpLink(s, addr, url, connected=True)
    try:
        import serial  # pyserial
    except ImportError:  # pragma: no cover - pyserial is a dependency
        raise LinkError(f"{url}: serial links need pyserial (pip install pyserial)") from None
    try:
        if scheme == "serial":
            port = parts.path or parts.netloc
            if not port:
                raise ValueError(f"URL {url!r} must name a device: serial:///dev/ttyUSB0?baudrate=115200")
            kw = _serial_kwargs(url, parse_qs(parts.query))
            kw.setdefault("baudrate", 115200)
            ser = serial.serial_for_url(port, timeout=timeout_s, write_timeout=timeout_s, **kw)
        else:
            ser = serial.serial_for_url(url, timeout=timeout_s, write_timeout=timeout_s)
    except ValueError:
        raise
    except Exception as e:  # noqa: BLE001 - serial.SerialException and friends
        raise LinkError(f"{url}: cannot open: {e}") from None
    return StreamLink(url, serial_obj=ser)


class TcpServer:
    """Rig side of ``tcp://``: accepts one client at a time; ``accept(timeout)`` -> StreamLink | None."""

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(1)
        h, p = self.sock.getsockname()[:2]
        self.url = f"tcp://{h}:{p}"
        self.client_url = f"socket://{h}:{p}"

    def fileno(self) -> int:
        return self.sock.fileno()

    def accept(self, timeout_s: float) -> Optional[StreamLink]:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not r:
            return None
        conn, _ = self.sock.accept()
        return StreamLink(self.client_url, sock=conn)

    def close(self):
        self.sock.close()


def listen_link(url: str):
    """Rig side: ``udp://`` -> UdpLink; ``tcp://`` -> TcpServer; ``pty://`` -> StreamLink on a pty.

    ``.url`` of the result is what the master should open (``client_url`` for TCP).
    """
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"listen URL {url!r} must look like udp://HOST:PORT, tcp://HOST:PORT or pty://")
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "udp":
        host, port = _hostport(url, parts)
        s = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((host, port))
        except OSError as e:
            raise LinkError(f"{url}: cannot listen: {e}") from None
        h, p = s.getsockname()[:2]
        return UdpLink(s, None, f"udp://{h}:{p}", connected=False)
    if scheme == "tcp":
        host, port = _hostport(url, parts)
        try:
            return TcpServer(host, port)
        except OSError as e:
            raise LinkError(f"{url}: cannot listen: {e}") from None
    if scheme == "pty":
        import pty
        import tty

        master_fd, slave_fd = pty.openpty()
        tty.setraw(master_fd)
        tty.setraw(slave_fd)
        name = os.ttyname(slave_fd)
        link = StreamLink(f"serial://{name}", fd=master_fd)
        link.slave_fd = slave_fd  # kept open so the pty survives until the master opens it
        link.url = f"serial://{name}?baudrate=115200"
        return link
    raise ValueError(f"listen URL {url!r}: scheme {scheme!r} not supported (udp://, tcp://, pty://)")


__all__ = ["Link", "LinkError", "UdpLink", "StreamLink", "TcpServer", "open_link", "listen_link"]
