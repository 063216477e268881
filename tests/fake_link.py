"""A stand-in for a device's port link (``pipelines.capture.ports.link``): it hands out one
port and keeps what failed on it, so a test can see a reader report an unplugged device."""

from __future__ import annotations


class OneLink:
    def __init__(self, port, generation: int = 1):
        self._port, self.failures, self.generation = port, [], generation

    def port(self):
        return self._port

    def failed(self, exc):
        self.failures.append(exc)

    def close(self):
        pass
