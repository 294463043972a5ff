#!/bin/bash
# The README main command as a new user meets it: a fresh clone, a fresh virtual environment, and
# empty asset, sequence, label and torch-extension caches (pip's own download cache is whatever the
# machine has). Prints the install and main-job wall times, the peak RSS and the summary.
#   benchmarks/fresh_clone_main_job.sh [REPO (default: this checkout)] [WORKDIR (default: /tmp/snn_cl_fresh)]
set -e
repo=${1:-$(cd "$(dirname "$0")/.." && pwd)}
work=${2:-/tmp/snn_cl_fresh}
rm -rf "$work" && mkdir -p "$work/cache" "$work/extensions"
git clone -q "$repo" "$work/clone" && cd "$work/clone"
echo "commit $(git log --oneline -1 | cut -c1-7); install start $(date +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
t0=$(date +%s.%N)
# the README's command, as it stands (extras and constraints included)
python3 -m venv .venv && .venv/bin/pip install -q -c constraints.txt -e '.[app]' > install.log 2>&1
t1=$(date +%s.%N)
echo "install $(echo "$t1 - $t0" | bc) s; main job start $(date +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
env -u SNN_CL_ASSETS SNN_CL_CACHE="$work/cache" TORCH_EXTENSIONS_DIR="$work/extensions" \
    /usr/bin/time -v .venv/bin/snn-cl-run > run.log 2> run.err || echo "main job FAILED (rc $?): $work/clone/run.err"
t2=$(date +%s.%N)
echo "main job $(echo "$t2 - $t1" | bc) s; end $(date +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
grep -E "Maximum resident" run.err || true
grep -E "^fold|^averaged" run.log || true
