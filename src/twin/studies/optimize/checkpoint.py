"""Reading an optimisation's checkpoint (written atomically by the run after every generation)."""

from __future__ import annotations

from pathlib import Path

import cloudpickle

from twin.core.errors import InputError


CHECKPOINT_VERSION = 2  # 2: with modes and DE; a version-1 checkpoint holds settings without them


def load_checkpoint(path: str | Path) -> dict:
    p = Path(path)
    try:
        data = cloudpickle.loads(p.read_bytes())
    except FileNotFoundError:
        raise InputError(f"checkpoint {str(p)!r} not found") from None
    except Exception as e:
        raise InputError(f"checkpoint {str(p)!r} cannot be read: {type(e).__name__}") from None
    if not isinstance(data, dict) or "version" not in data:
        raise InputError(f"{str(p)!r} is not a twin optimize checkpoint")
    if data["version"] != CHECKPOINT_VERSION:
        raise InputError(f"checkpoint {str(p)!r} was written by an older twin optimize (version {data['version']}); "
                         f"start the run again")
    return data
