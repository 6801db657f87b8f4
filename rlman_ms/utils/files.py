"""Writing files so that a kill or a failure never leaves a half-written one in place: write
beside the target under a temporary name, then rename (atomic on one file system)."""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path


def atomic_write_text(path, text: str) -> Path:
    """Write text to path through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path, obj, **kwargs) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, **kwargs) + "\n")


def atomic_write_csv(path, rows: list[dict], fields: list[str] | None = None) -> Path:
    """Rows (dicts) as a CSV with a header: fields, or the first row's keys."""
    out = io.StringIO(newline="")
    writer = csv.DictWriter(out, fieldnames=fields or list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write_text(path, out.getvalue())


@contextmanager
def atomic_file(path):
    """Yields a temporary path beside path for a writer that wants a file name (cv2.imwrite,
    savefig, h5py); on success it is renamed to path, on an error it is removed. The temporary
    name keeps path's suffix, for writers that pick the format from it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def staging_dir(target_dir):
    """A fresh temporary folder beside target_dir (same file system) to write into; removed
    afterwards whatever happens. Move finished files out of it with os.replace."""
    target_dir = Path(target_dir)
    target_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".staging-", dir=target_dir))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def sha256(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
