#!/usr/bin/env bash
# ctest, then pytest; both always run and both summaries are printed.
set -uo pipefail
cd "$(dirname "$0")/.."
ctest --test-dir build --output-on-failure -j2 --timeout 300
c=$?
.venv/bin/python -m pytest python/supervisor/tests -q -p no:cacheprovider -m "not long"
p=$?
echo "ctest exit $c, pytest exit $p"
[ $c -eq 0 ] && [ $p -eq 0 ]
