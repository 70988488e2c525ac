# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
.PHONY: setup build test demo bench faults clean

setup:
	@bash tools/setup.sh

build: setup

test: setup
	@bash tools/test.sh

demo: setup
	@.venv/bin/arcloop demo

bench: setup
	@bash tools/bench.sh

# The long fault-injection suite, outside `make test`'s budget: SIGKILL of the supervisor, the daemon and
# the twin at random layers, 20 trials each, resumed to the end (docs/reliability.md), and the tests marked
# long (the other fault kinds, the killed supervisor). ~30-60 min.
faults: setup
	@.venv/bin/python -m pytest python/supervisor/tests -q -p no:cacheprovider -m long
	@.venv/bin/python tools/kill_trials.py --trials 20 --layers 5 --out out/kill_trials

clean:
	rm -rf build
