"""Errors a user can cause: the CLI prints their message on one line and exits with status 2.

A message that tells the caller what to pass names the library's parameter, in backticks:
`despike=True`, `fs_hz`, `units='g'`, `steady=(A, B)` (PARAMETER matches them). A Python caller
reads the keyword to give; the command line prints its own option instead (twin.cli._flags maps
each parameter to its flag: --despike, --fs, --units g, --steady A:B).
"""

import re

PARAMETER = re.compile(r"`([A-Za-z_]\w*)(?:=([^`]*))?`")


class TwinError(Exception):
    """Base class for every error caused by user input (files, options, values)."""


class ModelError(TwinError):
    """A model file that is missing, malformed or lacks the named parts the code needs.

    problems: every individual problem found (the message joins them), for reports.
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = list(problems) if problems else [message]


class InputError(TwinError):
    """A bad option, value or data file."""


class DivergedError(TwinError):
    """A simulation a result depends on diverged; the CLI reports it and exits with status 3."""


def parse_number(text: str, what: str) -> float:
    """A finite float from text (an option value, a CSV cell), or InputError naming `what`."""
    import math

    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {str(text).strip()!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{what} must be finite, got {str(text).strip()!r}")
    return v


def read_toml(path, what: str) -> dict:
    """A TOML file's tables (UTF-8, a byte-order mark allowed), or InputError naming `what` and the file."""
    import tomllib
    from pathlib import Path

    p = Path(path)
    where = f"{what} {str(p)!r}"
    try:
        return tomllib.loads(p.read_text(encoding="utf-8-sig"))
    except OSError as e:
        raise InputError(f"cannot read {where}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{where} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{where} does not parse as TOML: {' '.join(str(e).split())}") from None
