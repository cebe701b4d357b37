# The few commands a person types. Every target depends on `setup` (idempotent, fast when done).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
SETUP_STAMP := $(VENV)/.hvlm-setup-stamp
LCM_JAR := build/lcm/hvlm_types.jar
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1

.PHONY: setup test test-unit faults demo eval bench soak train-perception spy spy-check hil-sim relay-demo key lint typecheck clean help
help:
	@echo "make setup | test | test-unit | faults | demo | eval | bench | soak | train-perception | spy | hil-sim | relay-demo | key | lint | typecheck | clean"

setup:
	@bash scripts/setup.sh

# Every test: the unit tier and the tests that start processes, open the LCM bus or run physics episodes.
test: setup
	$(PY) -m pytest $(PYTEST_ARGS)

# The fast tier: every test that starts no process, opens no bus and runs no physics episode (the
# markers `process`, `lcm_bus`, `physics`; tests/conftest.py fails a test that does one unmarked).
test-unit: setup
	$(PY) -m pytest -m unit $(PYTEST_ARGS)

# The fault-injection suite alone (every test marked @pytest.mark.fault_class, also part of `make test`),
# then a table per fault class: cases, handled, crashes.
faults: setup
	$(PY) -m pytest -m fault_class --fault-table -q -p no:cacheprovider $(PYTEST_ARGS)

# The main job: one full sim episode (image -> task -> gains -> controller -> MuJoCo) as separate
# processes. Pick the task scene and variation with SCENE=... SEED=..., the perception backend
# with BACKEND=simcnn|oracle|molmo|local:DIR (simcnn: the committed CNN reads the camera image).
# VIEW=1 also records it live to results/demo.rrd (Rerun).
SCENE ?= follow_surface
SEED ?= 0
BACKEND ?= simcnn
VIEW ?=
demo: setup
	$(PY) -m launcher.demo --scene $(SCENE) --seed $(SEED) --backend $(BACKEND) $(if $(VIEW),--record results/demo.rrd)

# The paper's evaluation in simulation: results/eval.json, results/eval.md, results/*.png, and a
# Rerun recording of each task's seed-0 episode, results/<task>_seed0.rrd (git-ignored).
eval: setup
	$(PY) -m launcher.evaluate --out results --backend $(BACKEND) --table-seeds 5 --retrieval-seeds 5

# Render the sim data set (cached in build/perception_data/), train the simcnn perception model and
# write its weights + model card into perception/data/simcnn/ (commit them). Progress bars on stderr.
# Three stages, exactly how the committed model was made (its model card records each): every scene
# from scratch, then two fine-tuning stages with more seeds of the scenes whose objects look alike
# (banana / sponge are both yellow; the egg is small) and of the scenes without a task.
TRAIN_SEEDS := --train-seeds 1000:1250
STAGE2_EXTRA := --extra-train grasp_soft:1300:1350 --extra-train grasp_deformable:1300:1350 \
	--extra-train grasp_fragile:1300:1350 --extra-train tool_poke:1300:1350 --extra-train ood_distractors:1300:1350
STAGE3_EXTRA := --extra-train grasp_soft:1300:1500 --extra-train grasp_deformable:1300:1500 \
	--extra-train grasp_fragile:1300:1400 --extra-train tool_poke:1300:1500 \
	--extra-train ood_distractors:1300:1400 --extra-train ood_empty_table:1300:1350
train-perception: setup
	$(PY) -m perception.simcnn train --out build/simcnn_stage1 $(TRAIN_SEEDS) $(TRAIN_ARGS)
	$(PY) -m perception.simcnn train --init build/simcnn_stage1 --out build/simcnn_stage2 --epochs 8 --lr 1e-3 $(TRAIN_SEEDS) $(STAGE2_EXTRA)
	$(PY) -m perception.simcnn train --init build/simcnn_stage2 --epochs 6 --lr 8e-4 $(TRAIN_SEEDS) $(STAGE3_EXTRA)

# lcm-spy with the project's types jar on CLASSPATH, so every channel decodes (under xvfb-run
# when there is no display). `make spy-check` verifies headlessly with lcm-spy's own type database.
spy: setup
	$(PY) -m launcher.spy

spy-check: setup
	$(PY) -m launcher.spy --check

# controller -> LCM -> hw_bridge -> DDS -> emulated G1 + its emulated Dex1-1 grippers, for two paper
# tasks (follow_surface, grasp_rigid) and the wireless remote's stop pressed during a task; exit 0
# only if follow_surface stays within the paper's error bounds, grasp_rigid lifts the cup, the stop
# ramps the arms out and latches, and no other safety limit was hit. ~2 min.
hil-sim: setup
	$(PY) -m hw_bridge.hil_sim

# Headline figures (controller tick, real-time loop jitter and state -> command latency over LCM,
# retrieval latency per database size, sim lockstep RTF, peak memory per process) -> results/bench.json
# and a table. ~5 min; BENCH_ARGS=--quick for a reduced check run (figures not for reporting).
bench: setup
	$(PY) benchmarks/bench_all.py --out results/bench.json $(BENCH_ARGS)

# The process stack for MINUTES (sim in real time) through every task scene in a loop, faults on a
# schedule (perception, retrieval and the sim bridge SIGKILLed and restarted, a STOP mid-task then a
# START, a 10 % lossy relay link), then the same scenes and seeds in process for the isolated rates:
# a table of episodes, successes, holds, restarts, RSS / fds / threads per process, overruns and
# anything lost -> results/soak.md and results/soak.json. SOAK_ARGS for more (python -m launcher.soak -h).
MINUTES ?= 30
soak: setup
	$(PY) -m launcher.soak --minutes $(MINUTES) --isolated --json results/soak.json --md results/soak.md $(SOAK_ARGS)

# The robot / ground-station link on two network namespaces (root): relay pair, signed frames,
# the host-only robot bus unreachable from the LAN. Prints PASS/FAIL per check.
relay-demo: setup
	$(PY) -m relay.netns_demo

# The per-deployment relay key (make setup makes one if there is none): KEY=PATH, default
# $$HVLM_RELAY_KEY or ~/.config/hvlm/relay.key. Copy it to the other end (scp -p); never run it twice.
key: setup
	$(PY) -m relay keygen $(if $(KEY),--key $(KEY))

lint: setup
	$(VENV)/bin/ruff check .

typecheck: setup
	$(VENV)/bin/mypy lcm_types runtime launcher g1_description sim_bridge rt_controller retrieval perception hw_bridge relay

clean:
	rm -rf build lcm_types/hvlm .pytest_cache results/.tmp
