"""On-disk cache of finished runs: one JSON file per run key, written atomically.

Layout: ``<dir>/<key>.json`` holding ``{"key", "code_version", "kind", "scenario", "seed",
"result"}``. A file is written to a temporary name in the same directory and renamed into
place (``os.replace``), so a reader sees either no file or a complete one, and an
interrupted sweep loses at most the runs in flight. Unreadable or mismatching files count
as missing (the run is simply repeated).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..io.atomic import FILE_MODE
from ..io.atomic import write_atomic as _write_atomic
from .spec import RunSpec, code_version

__all__ = ['RunCache', 'write_atomic', 'FILE_MODE']


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` (its folder created) via a temporary file in the same directory and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_atomic(path, text)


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
