"""The package's one JSON writer and the checks of an output directory before a study starts.

``results.json``, ``summary.json`` and the long runs' ``run_<i>.json`` all go through
:func:`write_json`: plain JSON (numpy scalars and arrays become numbers and lists, NaN and
infinities become ``null``), written under a temporary name and renamed, so an interrupted
write never leaves half a file and processes sharing a directory never write the same file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from swf_gtsam.errors import OutputError

__all__ = ["json_safe", "write_json", "prepare_output_dir"]


def json_safe(x: Any) -> Any:
    """``x`` as plain JSON data: mappings, lists, numbers, strings; NaN/inf as ``None``.

    Mapping keys become strings; tuples and numpy arrays become lists; numpy scalars Python
    numbers.
    """
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(data: Any, path: str | os.PathLike[str], *, indent: int = 1) -> Path:
    """Write ``json_safe(data)`` to ``path`` atomically (temporary name, then rename)."""
    target = Path(path)
    text = json.dumps(json_safe(data), indent=indent, allow_nan=False) + "\n"
    # a name of this process' own: processes sharing the directory never write the same file
    tmp = target.with_name(f"{target.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, target)
    return target


def prepare_output_dir(
    out_dir: str | os.PathLike[str], files: Iterable[str] = (), *, option: str = "--out"
) -> Path:
    """Create ``out_dir`` if needed and check that ``files`` can be written into it.

    Called before a study computes anything, so that a bad ``--out`` fails at once instead of
    after the work. Existing files of the same names are overwritten later (a rerun replaces
    its outputs).

    Raises:
        OutputError: ``out_dir`` is an existing file (or has one among its parents), cannot be
            created, is not writable, or one of ``files`` exists as a directory.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is an existing file, not a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option} {out}: {parent} is a file, not a directory")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot create the directory ({exc.strerror})") from None
    try:
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise OutputError(f"{option} {out}: directory is not writable ({exc.strerror})") from None
    for name in files:
        if (out / name).is_dir():
            raise OutputError(f"{option} {out}: {out / name} is a directory, cannot write the file")
    return out
