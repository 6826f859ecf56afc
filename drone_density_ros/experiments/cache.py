"""On-disk cache of finished runs: one JSON file per run key, written atomically.

Layout: ``<dir>/<key>.json`` holding ``{"key", "code_version", "kind", "scenario", "seed",
"result"}``. A file is written to a temporary name in the same directory and renamed into
place (``os.replace``), so a reader sees either no file or a complete one, and an
interrupted sweep loses at most the runs in flight. Unreadable or mismatching files count
as missing (the run is simply repeated).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .spec import RunSpec, code_version

__all__ = ['RunCache', 'write_atomic', 'FILE_MODE']


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()
"""Permissions of written files: 0666 minus the umask, as ``open()`` would create them."""


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same directory and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'w') as fp:
            fp.write(text)
            fp.flush()
            os.fsync(fp.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


class RunCache:
    """Finished runs of a sweep, keyed by :attr:`RunSpec.key`.

    Parameters
    ----------
    directory : str or Path
        Where the per-run JSON files live (created on first write).
    """

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        """File of one key."""
        return self.directory / f'{key}.json'

    def get(self, spec: RunSpec) -> dict | None:
        """The cached result of ``spec``, or None when absent or unreadable."""
        try:
            data = json.loads(self.path(spec.key).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get('key') != spec.key or not isinstance(data.get('result'), dict):
            return None
        return data['result']

    def put(self, spec: RunSpec, result: dict) -> None:
        """Store the result of ``spec`` atomically."""
        record = {'key': spec.key, 'code_version': code_version(), 'kind': spec.kind, 'seed': spec.seed,
                  'scenario': spec.scenario, 'result': result}
        write_atomic(self.path(spec.key), json.dumps(record, indent=1, sort_keys=True) + '\n')

    def __len__(self) -> int:
        return sum(1 for _ in self.directory.glob('*.json')) if self.directory.is_dir() else 0
