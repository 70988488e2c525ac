# The two commands of the README: `make demo` and `make test`. Both set up what is missing first.
.PHONY: setup build test demo bench clean

setup:
	@bash tools/setup.sh

build: setup

test: setup
	@bash tools/test.sh

demo: setup
	@.venv/bin/arcloop demo

bench: setup
	@bash tools/bench.sh

clean:
	rm -rf build
