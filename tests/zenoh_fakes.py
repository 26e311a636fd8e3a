"""Stand-ins for the parts of a zenoh sample the inboxes and the relay read: ``payload`` (its ``len`` and
``to_bytes()``) and ``key_expr``, without a session."""

from __future__ import annotations


class FakePayload:
    """A payload of the given bytes; ``copied`` says whether ``to_bytes()`` was called."""

    def __init__(self, data: bytes):
        self.data = data
        self.copied = False

    def __len__(self):
        return len(self.data)

    def to_bytes(self):
        self.copied = True
        return self.data


class FakeSample:
    def __init__(self, data: bytes, key: str = "test/key"):
        self.payload = FakePayload(data)
        self.key_expr = key
