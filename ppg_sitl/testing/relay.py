"""A lossy UDP relay between a vehicle and a client, on loopback, for link tests.

::

    vehicle --(to vehicle_port)--> [relay] --(from client side)--> client_addr
    vehicle <--(from vehicle_port)-- [relay] <--(to the client side)-- client

The vehicle is told to send to ``relay.vehicle_port`` (``--gcs-port`` or
``--api-port``); the relay forwards to the client listening at ``client_addr``
(pymavlink ``udpin:``, MAVSDK ``udpin://``), and the client's answers, sent
back to the relay's client-side socket, go to whatever address the vehicle
last sent from.  Each datagram is dropped with probability ``loss_up``
(client -> vehicle) or ``loss_down`` (vehicle -> client), drawn from one
seeded ``random.Random`` per direction, so a run's drop pattern is fixed by
the seed and the order of the datagrams.  ``counts`` holds what went through
and what was dropped.  Loopback only: both sockets bind 127.0.0.1.
"""

from __future__ import annotations

import random
import select
import socket
import threading
from collections.abc import Callable


class LossyRelay:
    def __init__(self, client_addr: tuple[str, int], loss_up: float = 0.2, loss_down: float = 0.2,
                 seed: int = 0, drop: Callable[[str, bytes], bool] | None = None):
        self.client_addr = client_addr
        self.set_loss(loss_up, loss_down, seed)
        #: optional drop(direction, data) -> bool, asked after the random draw said "keep"
        self.drop = drop
        self.vehicle_sock = self._bind()
        self.client_sock = self._bind()
        self.vehicle_addr: tuple[str, int] | None = None

    def set_loss(self, loss_up: float, loss_down: float, seed: int = 0) -> None:
        """New loss probabilities and seed, and ``counts`` from zero (also while running: one
        vehicle serves several link tests)."""
        for p in (loss_up, loss_down):
            if not 0.0 <= p < 1.0:
                raise ValueError(f"a loss probability must be in [0, 1): {p}")
        self._rnd_up, self._rnd_down = random.Random(seed * 2 + 1), random.Random(seed * 2 + 2)
        self.loss_up, self.loss_down = float(loss_up), float(loss_down)
        self.counts = {"up": 0, "up_dropped": 0, "down": 0, "down_dropped": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)

    @staticmethod
    def _bind() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        return s

    @property
    def vehicle_port(self) -> int:
        """Where the vehicle must send (its GCS or API port)."""
        return self.vehicle_sock.getsockname()[1]

    def start(self) -> LossyRelay:
        self._thread.start()
        return self

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.vehicle_sock.close()
        self.client_sock.close()

    def _keep(self, direction: str, data: bytes) -> bool:
        rnd, loss = (self._rnd_up, self.loss_up) if direction == "up" else (self._rnd_down, self.loss_down)
        keep = rnd.random() >= loss
        if keep and self.drop is not None and self.drop(direction, data):
            keep = False
        self.counts[direction if keep else direction + "_dropped"] += 1
        return keep

    def _run(self) -> None:
        socks = [self.vehicle_sock, self.client_sock]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                while True:
                    try:
                        data, addr = s.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP port unreachable from a client not yet listening
                        break
                    try:
                        if s is self.vehicle_sock:
                            self.vehicle_addr = addr
                            if self._keep("down", data):
                                self.client_sock.sendto(data, self.client_addr)
                        elif self.vehicle_addr is not None and self._keep("up", data):
                            self.vehicle_sock.sendto(data, self.vehicle_addr)
                    except OSError:
                        pass  # the other end is not listening (yet): a lost datagram
