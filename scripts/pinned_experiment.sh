#!/usr/bin/env bash
# Run (or resume) an experiment from a snapshot of one pinned commit, so that a run lasting many sessions keeps
# one code version while main's core changes: the run cache is keyed on the core's sources, and a cache written by
# the pinned commit is only valid for it (experiments/spec.py, code_version).
#
#   scripts/pinned_experiment.sh COMMIT NAME OUT [experiment options ...]
#   e.g. scripts/pinned_experiment.sh 8904440 capacity results/capacity --workers 2
#
# The snapshot (git archive of COMMIT: drone_density_ros/ and config/) goes to $TMPDIR (default /tmp) and is reused;
# the experiment runs with the snapshot first on the import path and writes to OUT (cache in OUT/cache).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -lt 3 ]; then
    echo "usage: scripts/pinned_experiment.sh COMMIT NAME OUT [experiment options ...]" >&2
    exit 2
fi
commit="$(git -C "$root" rev-parse --verify --quiet "$1^{commit}")" || { echo "COMMIT: '$1' is not a commit of $root" >&2; exit 2; }
name="$2"
out="$(realpath -m "$3")"
shift 3
snap="${TMPDIR:-/tmp}/drone_density_ros-${commit:0:12}"
if [ ! -d "$snap/drone_density_ros" ]; then
    mkdir -p "$snap.part"
    git -C "$root" archive "$commit" drone_density_ros config | tar -x -C "$snap.part"
    mv "$snap.part" "$snap"
fi
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
cd "$snap"                                  # python -m puts the working directory first on the import path
export PYTHONPATH="$snap${PYTHONPATH:+:$PYTHONPATH}"
python3 -c "import drone_density_ros.experiments.spec as s; print('[pinned] commit ${commit:0:12}, core', s.code_version(), 'from', s.__file__)" >&2
exec python3 -m drone_density_ros.cli.experiment "$name" --out "$out" "$@"
