"""Hydra override values as text: quoted, so that any path reads back as itself (a multirun job folder,
``<num>_<override_dirname>``, holds ``=`` and ``,``)."""
from __future__ import annotations

import re
import shlex

__all__ = ["hydra_quote", "shell_override"]


def hydra_quote(value: str, quote: str = "'") -> str:
    """``value`` as a Hydra quoted string (``quote``: ``'`` or ``"``), read back by Hydra as ``value`` itself."""
    value = str(value)
    # Hydra's quoted strings: a backslash run is doubled only before a quote or the closing quote
    value = re.sub(rf"(\\+)(?={quote}|$)", lambda m: m.group(1) * 2, value)
    return quote + value.replace(quote, "\\" + quote) + quote


def shell_override(key: str, value: str) -> str:
    """``key=value`` as typed in a shell: as is for a plain path (letters, digits, ``_ . / -``), else
    Hydra-quoted and shell-quoted (``'key="value"'``)."""
    value = str(value)
    if re.fullmatch(r"[\w./-]+", value) and re.search(r"[^\d.]", value):  # not read as a number either
        return f"{key}={value}"
    return shlex.quote(f"{key}={hydra_quote(value, quote=chr(34))}")
