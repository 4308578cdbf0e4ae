#!/bin/sh
# Alternate benchmarks/figures.py between two source trees, ROUNDS times each, one line per run:
#   benchmarks/ab.sh OLD_SRC NEW_SRC ROUNDS [figures.py options]
# e.g. an old tree made with `git worktree add /tmp/old 8028ba4`: benchmarks/ab.sh /tmp/old/src src 3
# Alternating cancels most of the drift of a shared machine's load; compare medians.
old=$1; new=$2; rounds=$3; shift 3
here=$(cd "$(dirname "$0")/.." && pwd)
for r in $(seq 1 "$rounds"); do
  for side in old new; do
    if [ $side = old ]; then src=$old; else src=$new; fi
    (cd /tmp && PYTHONPATH=$(cd "$here" && cd "$src" && pwd) "$here/.venv/bin/python" "$here/benchmarks/figures.py" "$@" | sed "s/^/$side /")
  done
done
