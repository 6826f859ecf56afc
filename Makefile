# drone_density_ros: every target runs the idempotent set-up first (seconds when nothing changed).
SHELL := /bin/bash
ENV := source scripts/env.sh &&

.PHONY: setup run test lint bounds bench bench-quick bench-fuzz bench-graph experiments clean

setup:
	@scripts/setup.sh

## The main job: the whole ROS graph on the default scenario, recorded (output in runs/).
run: setup
	@$(ENV) ros2 run drone_density_ros swarm config/default.yaml

## Lint, docstring style and the whole test suite: on two workers, then the wall-clock tests alone (setup.cfg).
test: setup
	@$(ENV) ruff check . && python -m pytest -m 'not wallclock' && python -m pytest -n 0 -m wallclock

lint: setup
	@$(ENV) ruff check .

bounds: setup
	@$(ENV) ros2 run drone_density_ros bounds --table

## Controller benchmark (closed loop, the paper's scenarios and N = 25, 50).
bench: setup
	@$(ENV) ros2 run drone_density_ros bench --json runs/bench.json

bench-quick: setup
	@$(ENV) ros2 run drone_density_ros bench --quick

## 1000 random scenarios through the closed loop, checked in continuous time (about 30 min on 2 cores).
bench-fuzz: setup
	@$(ENV) ros2 run drone_density_ros bench --fuzz 1000 --out runs/fuzz

## ROS graph performance (real time N = 25, lock-step N = 7).
bench-graph: setup
	@$(ENV) ros2 run drone_density_ros bench_graph

## The paper's experiments, full mode (long; see README for run times).
experiments: setup
	@$(ENV) for e in tables horizon-sweep validation capacity disturbance robustness margins; do ros2 run drone_density_ros experiment $$e || exit 1; done

clean:
	rm -rf build install log
