"""Library parameters as the command line spells them.

The library's errors name the parameter a caller should change, in backticks (`despike=True`,
`fs_hz`; twin.core.errors.PARAMETER); the CLI prints the option that sets it (--despike, --fs).
A parameter not listed in FLAGS is spelled as its option: `overwrite` is --overwrite, `down_at_s`
would need an entry (tests/test_cli_flags.py checks that every parameter the library names has an
option of that spelling).
"""

from __future__ import annotations

import re

from twin.core.errors import PARAMETER

# parameter -> option, where the two are not spelled alike (name with _ for -, prefixed --).
FLAGS = {
    "fs_hz": "--fs", "range_g": "--range", "lowpass_hz": "--lowpass", "highpass_hz": "--highpass",
    "timestep_s": "--dt", "down_at_s": "--down-at", "plateau_s": "--plateau-s", "plateau_rpm": "--plateau-rpm",
    "n": "--lhs", "target": "--target", "profile_genes": "--profile-genes", "clearance_mm": "--clearance-mm",
}


def flag(name: str) -> str:
    """The option that sets a library parameter."""
    return FLAGS.get(name, "--" + name.replace("_", "-"))


def _value(text: str) -> str:
    """A parameter's value as typed on the command line: True is the bare flag, quotes dropped,
    a pair (A, B) written A:B."""
    v = text.strip()
    if len(v) >= 2 and v[0] == v[-1] and v[0] in "'\"":
        v = v[1:-1]
    pair = re.fullmatch(r"\((.+?),\s*(.+?)\)", v)
    return f"{pair[1]}:{pair[2]}" if pair else v


def render(message: str) -> str:
    """A library message with each parameter it names shown as its option."""
    def one(m: re.Match) -> str:
        name, value = m.group(1), m.group(2)
        if value is None or value.strip() == "True":
            return flag(name)
        return f"{flag(name)} {_value(value)}"

    return PARAMETER.sub(one, message)
