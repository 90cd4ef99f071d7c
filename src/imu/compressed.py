"""Open recording files transparently whether plain or ``.xz`` / ``.gz`` / ``.bz2`` compressed.

The compression is recognised from the file's magic bytes (not only its suffix), so a renamed
file still opens; :func:`strip_compression_suffix` gives the name without ``.xz``/``.gz``/``.bz2``
(used for the format detection by suffix and for recording names).
"""
from __future__ import annotations

import bz2
import gzip
import io
import lzma
from pathlib import Path
from typing import IO

from src.utils.errors import DataError

__all__ = ["open_text", "compression_of", "strip_compression_suffix", "COMPRESSED_SUFFIXES"]

COMPRESSED_SUFFIXES = (".xz", ".gz", ".bz2")
_MAGIC = ((b"\xfd7zXZ\x00", "xz"), (b"\x1f\x8b", "gz"), (b"BZh", "bz2"))


def compression_of(path: str | Path) -> str | None:
    """``"xz"``, ``"gz"``, ``"bz2"`` or None (plain), from the first bytes of the file."""
    try:
        with open(path, "rb") as f:
            head = f.read(6)
    except OSError:
        return None
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    return None


def strip_compression_suffix(path: str | Path) -> Path:
    """``a/b.txt.xz`` -> ``a/b.txt`` (unchanged when there is no compression suffix)."""
    p = Path(path)
    return p.with_suffix("") if p.suffix.lower() in COMPRESSED_SUFFIXES else p


#: byte-order marks of the Unicode encodings other than UTF-8 (longest first: UTF-32 LE starts like UTF-16 LE)
_BOMS = ((b"\xff\xfe\x00\x00", "utf-32"), (b"\x00\x00\xfe\xff", "utf-32"), (b"\xff\xfe", "utf-16"),
         (b"\xfe\xff", "utf-16"))


def _text_encoding(head: bytes) -> str | None:
    """``"utf-16"`` / ``"utf-32"`` (which read the byte-order mark and drop it) for text that starts with
    such a mark, or that is UTF-16 without one (Windows' "Unicode text": every second byte of its first
    ASCII characters is NUL); None for anything else (UTF-8, or not text)."""
    for bom, enc in _BOMS:
        if head.startswith(bom):
            return enc
    even, odd = head[0::2], head[1::2]
    n = min(len(even), len(odd))
    if n >= 4:
        if not any(odd[:n]) and all(0x09 <= b < 0x80 for b in even[:n]):
            return "utf-16-le"
        if not any(even[:n]) and all(0x09 <= b < 0x80 for b in odd[:n]):
            return "utf-16-be"
    return None


def open_text(path: str | Path, encoding: str = "utf-8", errors: str = "replace") -> IO[str]:
    """Text-mode handle on a plain or compressed file (newline translation as :func:`open`).

    A file saved as UTF-16 or UTF-32 (a byte-order mark, or UTF-16 text without one) is decoded as such,
    whatever ``encoding`` says (Windows' "Unicode text" re-save of a CSV), so every reader sees its text
    rather than NUL-laced characters. A corrupt or truncated compressed stream raises :class:`DataError`
    naming the file when read.
    """
    kind = compression_of(path)
    opener = None if kind is None else {"xz": lzma.open, "gz": gzip.open, "bz2": bz2.open}[kind]
    try:
        with (open(path, "rb") if opener is None else opener(path, "rb")) as f:
            head = f.read(64)
    except (EOFError, OSError, lzma.LZMAError):
        head = b""  # unreadable: the text open below raises (or _Checked reports the corrupt stream)
    encoding = _text_encoding(head) or encoding
    if opener is None:
        return open(path, "r", encoding=encoding, errors=errors)
    return _Checked(opener(path, "rt", encoding=encoding, errors=errors), path)


class _Checked(io.TextIOBase):
    """Wrap a decompressing text stream so decoder errors become one-line DataErrors."""

    def __init__(self, f: IO[str], path: str | Path) -> None:
        self._f = f
        self._path = path

    def _call(self, fn, *a):
        try:
            return fn(*a)
        except (EOFError, OSError, lzma.LZMAError) as e:
            raise DataError(self._path, f"corrupt or truncated compressed file ({e})") from None

    def read(self, size: int = -1) -> str:  # type: ignore[override]
        return self._call(self._f.read, size)

    def readline(self, size: int = -1) -> str:  # type: ignore[override]
        return self._call(self._f.readline, size)

    def __iter__(self):
        return self

    def __next__(self) -> str:
        line = self.readline()
        if not line:
            raise StopIteration
        return line

    def readable(self) -> bool:
        return True

    def close(self) -> None:
        self._f.close()
        super().close()
