# drone_density_ros: every target runs the idempotent set-up first (seconds when nothing changed).
SHELL := /bin/bash
ENV := source scripts/env.sh &&

.PHONY: setup run test lint bounds clean

setup:
	@scripts/setup.sh

## The main job on the default scenario.
run: setup
	@$(ENV) ros2 run drone_density_ros bounds --scenario config/default.yaml

## Lint, docstring style and the whole test suite.
test: setup
	@$(ENV) ruff check . && python -m pytest

lint: setup
	@$(ENV) ruff check .

bounds: setup
	@$(ENV) ros2 run drone_density_ros bounds --table

clean:
	rm -rf build install log
