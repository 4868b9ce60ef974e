"""Files the rig writes whole: written beside their target and renamed over it, so a reader
never sees half a file, whatever stops the writer."""
from __future__ import annotations

import json
import os
from pathlib import Path


def atomic_write(path, data, *, write=None) -> Path:
    """Write ``data`` (``str`` or ``bytes``) to ``path`` atomically; return ``path``.

    ``write(tmp_path)``, when given instead of ``data``, writes the file
    itself (a DataFrame's ``to_parquet``, say). The temporary name carries
    the process id, so two processes writing the same file never share one.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    try:
        if write is not None:
            write(tmp)
        elif isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write_json(path, obj, *, indent: int = 2, default=None) -> Path:
    """``obj`` as JSON, written with :func:`atomic_write`."""
    return atomic_write(path, json.dumps(obj, indent=indent, default=default))
