# The two commands of the README. Each does its own set-up.
.PHONY: example test lint setup bench

setup:
	@bash scripts/setup.sh

example: setup
	.venv/bin/gfvla example --out example_output

test: setup
	.venv/bin/python -m pytest -n 2 --dist loadgroup -q

lint: setup
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .

bench: setup
	.venv/bin/python benchmarks/run_all.py $(BENCH_ARGS)
