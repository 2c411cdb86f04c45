"""Shared helpers of the studies tests."""

import builtins
import io

import pytest


class Interrupted(BaseException):
    """Raised in the middle of a file write: a process killed while writing."""


@pytest.fixture
def die_mid_write(monkeypatch):
    """``die_mid_write(part)``: from now on, writing text to a file whose path contains ``part`` writes
    the first half of the text and raises :class:`Interrupted` (``builtins.open`` and ``io.open``, the
    latter behind ``pathlib.Path.write_text``). Returns the exception class to expect."""

    def arm(part: str):
        real_open = builtins.open

        def open_(file, mode="r", *a, **k):
            f = real_open(file, mode, *a, **k)
            if "w" not in mode or "b" in mode or part not in str(file):
                return f

            class Half:
                def __enter__(self):
                    return self

                def __exit__(self, *exc):
                    f.close()
                    return False

                def write(self, text):
                    f.write(text[: len(text) // 2])
                    f.flush()
                    raise Interrupted()

                def __getattr__(self, name):
                    return getattr(f, name)

            return Half()

        monkeypatch.setattr(builtins, "open", open_)
        monkeypatch.setattr(io, "open", open_)
        return Interrupted

    return arm
