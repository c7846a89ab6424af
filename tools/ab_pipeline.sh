#!/usr/bin/env bash
# Paired before / after of the whole-frame suite: `labelprop-bench 'suites=[pipeline]'` on a git
# revision and on this checkout, alternating (old, new, old, new, ...) in one window, so that the
# machine's drift hits both sides alike (docs/performance.md, "Whole frame").
#
#   bash tools/ab_pipeline.sh REVISION [ROUNDS] [extra labelprop-bench overrides...]
#   bash tools/ab_pipeline.sh 8ed96aa 2
#
# The old side runs this checkout's venv with PYTHONPATH at a temporary worktree of REVISION (its
# packages then shadow the editable install); both sides read the same simulated drive. Each run's
# bench.log, bench.json and pipeline.json stay under runs/ab-pipeline/<stamp>/<side><round>/.
set -euo pipefail
rev=${1:?usage: tools/ab_pipeline.sh REVISION [ROUNDS] [overrides...]}
rounds=${2:-2}
shift $(( $# >= 2 ? 2 : 1 ))
here=$(cd "$(dirname "$0")/.." && pwd)
py="$here/.venv/bin/python"
[ -x "$py" ] || { echo "ab_pipeline: no $py; run 'make test' or 'make demo' first" >&2; exit 2; }
out="$here/runs/ab-pipeline/$(date +%Y%m%d_%H%M%S)"
old=$(mktemp -d)/old
git -C "$here" worktree add -q --detach "$old" "$rev"
trap 'git -C "$here" worktree remove --force "$old"' EXIT
mkdir -p "$out"
data="$out/data"
for round in $(seq 1 "$rounds"); do
  for side in old new; do
    dir="$out/$side$round"
    mkdir -p "$dir"
    [ -d "$data" ] && ln -s "$data" "$dir/data"  # the drive simulated by the first run, shared
    if [ "$side" = old ]; then
      path="$old/framework:$old/plugins/srunet:$old/plugins/kpconv:$old/plugins/example"
    else
      path=""
    fi
    PYTHONPATH="$path" "$py" -c "import sys; from labelprop.apps.bench import main; sys.argv[0] = 'labelprop-bench'; main()" \
      'suites=[pipeline]' 'options.pipeline.odometry=[]' "hydra.run.dir=$dir" "$@" > "$dir/bench.log" 2>&1
    [ -d "$data" ] || mv "$dir/data" "$data"
    echo "== $side, round $round ($rev for old)"
    grep -A4 "whole frame on" "$dir/bench.log" | tail -3
  done
done
echo "runs in $out"
