"""A UDP receiver on loopback for the tests of the VMC output."""

from __future__ import annotations

import socket
import threading

__all__ = ["Receiver"]


class Receiver:
    """Datagrams arriving on a loopback UDP port, gathered by a thread."""

    def __init__(self, port: int = 0) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        try:
            self.socket.bind(("127.0.0.1", port))
        except OSError:
            self.socket.close()
            raise
        self.socket.settimeout(0.2)
        self.port = self.socket.getsockname()[1]
        self.datagrams: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.datagrams.append(self.socket.recv(65536))
            except TimeoutError:
                continue

    def wait(self, count: int, seconds: float = 10.0) -> list[bytes]:
        from waiting import wait_for

        wait_for(lambda: len(self.datagrams) >= count, f"{count} datagrams", seconds)
        return list(self.datagrams)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.socket.close()
