"""Regenerate the stored searches of ``test/test_coordination_search.py`` (run from the repository root).

    python test/data/make_coordination_plans.py

The coordination layer's planner run on the cases of ``drone_density_ros/cli/search_bench.py`` (``SEARCH_CASES``):
stored are each attempt's status, search nodes and moves, the plan's shape and the SHA-256 of its positions' bytes,
and the flight estimate. Regenerate only when the search's behaviour changes on purpose, and say in the commit
message why the stored plans moved. (The file of 2026-12-25 was written by the Python search of db949cc, before it
was compiled: the compiled one reproduces it.)
"""

from __future__ import annotations

import json
from pathlib import Path

from drone_density_ros.cli.search_bench import SEARCH_CASES, run_search

HERE = Path(__file__).resolve().parent
STORED_KEYS = ('attempts', 'plan', 'flight_s')


def main() -> None:
    stored = {}
    for label, spec, seed, budget in SEARCH_CASES:
        got = run_search(spec, seed, budget)
        stored[label] = {k: got[k] for k in STORED_KEYS}
        print(label, got['attempts'], got['plan'] and got['plan']['shape'], f"{got['wall_s']:.2f} s", flush=True)
    (HERE / 'coordination_plans.json').write_text(json.dumps(stored, indent=1) + '\n')


if __name__ == '__main__':
    main()
