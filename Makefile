# drone_density_ros: every target runs the idempotent set-up first (seconds when nothing changed).
SHELL := /bin/bash
ENV := source scripts/env.sh &&

.PHONY: setup run test lint bounds bench bench-quick bench-graph experiments clean

setup:
	@scripts/setup.sh

## The main job: the whole ROS graph on the default scenario, recorded (output in runs/).
run: setup
	@$(ENV) ros2 run drone_density_ros swarm config/default.yaml

## Lint, docstring style and the whole test suite.
test: setup
	@$(ENV) ruff check . && python -m pytest

lint: setup
	@$(ENV) ruff check .

bounds: setup
	@$(ENV) ros2 run drone_density_ros bounds --table

## Controller benchmark (closed loop, the paper's scenarios and N = 25, 50).
bench: setup
	@$(ENV) ros2 run drone_density_ros bench --json runs/bench.json

bench-quick: setup
	@$(ENV) ros2 run drone_density_ros bench --quick

## ROS graph performance (real time N = 25, lock-step N = 7).
bench-graph: setup
	@$(ENV) ros2 run drone_density_ros bench_graph

## The paper's experiments, full mode (long; see README for run times).
experiments: setup
	@$(ENV) for e in tables horizon-sweep validation; do ros2 run drone_density_ros experiment $$e || exit 1; done

clean:
	rm -rf build install log
