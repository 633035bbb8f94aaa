# make demo  — set everything up and run the main job end to end (SQLite under runs/)
# make test  — set everything up and run the test suite
# make bench — the benchmarks (numbers into reports/)
# make bench-push — issue 31's push bench: every arm × 3 seeds on val 150, paired against its start
# make bench-sweep — issue 16's sweep (6 methods, 3–5 seeds), Table I, Fig. 2 / Fig. 3 (hours)
# make yolo-setup — the optional YOLO11 detector in its own .venv-yolo (torch 2.14.1)
# make bench-yolo — dataset, ≤ 18 min YOLO11n training, perception benchmark (yolo vs colour)
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
VGPA := $(VENV)/bin/vgpa
STAMP := $(VENV)/.installed
# the id of the newest run in the default database (expanded by the shell at each use)
LAST_RUN = $$($(PY) -c "from vgpa_cli.db.store import Store; print(Store().list_runs()[-1].id)")
# The yolo extra needs torchvision 0.29.1, which runs only beside torch 2.14.1 (a CUDA build
# that runs on the CPU), while the base install keeps torch 2.13.0: so it gets its own venv.
YVENV ?= .venv-yolo
YPY := $(YVENV)/bin/python
YSTAMP := $(YVENV)/.installed

.PHONY: setup yolo-setup test demo bench bench-speed bench-push bench-yolo clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# the exact CPU torch from this machine's disk; an unpinned one pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	# ray: the sweep's Ray backend is tested on a local instance (test_sweep.py);
	# postgres: psycopg 3, tested against a throwaway local server (test_postgres.py);
	# export: onnx + onnxruntime, the ONNX export checked against torch (test_export.py);
	# contrib: sb3-contrib's TQC, whose compiled update test_fast_updates.py checks. JAX and
	# jaxlib (the compiled updates) come with the base install, from this machine's disk
	$(PY) -m pip install --quiet -e '.[test,ray,postgres,export,contrib]'
	touch $(STAMP)

setup: $(STAMP)

$(YSTAMP): pyproject.toml Makefile
	test -x $(YPY) || $(PYTHON) -m venv $(YVENV)
	$(YPY) -m pip install --quiet torch==2.14.1 torchvision==0.29.1
	$(YPY) -m pip install --quiet -e '.[test,yolo]'
	touch $(YSTAMP)

yolo-setup: $(YSTAMP)

# the main suite in the base venv (test_yolo's training test skips there; test_postgres starts
# its own PostgreSQL server with initdb/pg_ctl, and skips only where none is installed), then
# the yolo tests for real in .venv-yolo
test: setup yolo-setup
	# the house's import contracts (.importlinter): layers, one folder per method, what a robot's
	# policy may import, who may import the teachers
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q
	$(YPY) -m pytest -q tests/test_yolo.py

# the committed suites are certified by the oracle (`vgpa scenarios gen --out scenarios --seed 0`
# regenerates them byte for byte in about a minute); the demo uses them as they are
demo: setup
	$(VGPA) scenarios list scenarios/test
	$(VGPA) scenarios show scenarios/test/test-slight-000.json --png reports/scenes/test-slight-000.png
	$(VGPA) scenarios show scenarios/test/test-moderate-000.json --png reports/scenes/test-moderate-000.png
	$(VGPA) scenarios show scenarios/test/test-dense-000.json --png reports/scenes/test-dense-000.png
	$(VGPA) eval --baseline direct --suite scenarios/test --trials 3 --perception camera
	$(VGPA) eval --baseline scripted-push --suite scenarios/test --trials 3 --perception camera
	# the suite's ceiling: the privileged oracle (true world, plan search in a copy of it)
	$(VGPA) eval --baseline oracle --suite scenarios/test --trials 3 --perception camera
	# the trained policy shipped with the package (issue 25's vgpa-ibrl seed 2, chosen on val: learnt π^H, push, grasp)
	$(VGPA) eval --pretrained --suite scenarios/test --trials 3 --perception camera
	# a short VGPA run (smoke preset), evaluated beside the baselines, then Table I
	$(VGPA) train --method vgpa --preset smoke --seed 0 --scenarios scenarios/train
	$(VGPA) eval --run $(LAST_RUN) --suite scenarios/test --trials 1 --perception camera
	# episode GIFs of one dense scene: the scripted push, the shipped policy, the short run
	$(VGPA) render --baseline scripted-push --scenario scenarios/test/test-dense-000.json
	$(VGPA) render --pretrained --scenario scenarios/test/test-dense-000.json
	$(VGPA) render --run $(LAST_RUN) --scenario scenarios/test/test-dense-000.json
	# Table I, the figures and the results page, the committed record (results/) shown first
	# and labelled, what the demo ran after it; the page's path is the last line printed
	$(VGPA) report --out reports --html --record sqlite:///results/vgpa-results.db

bench: setup
	$(PY) benchmarks/env_throughput.py
	$(PY) benchmarks/calibration.py
	$(PY) benchmarks/tune_scripted_push.py --suite scenarios/train
	$(PY) benchmarks/perception.py --suite scenarios
	$(PY) benchmarks/train_vgpa.py --preset default --seed 0
	# issue 15: every baseline and every finished run of that database (the run just trained)
	# on the 60 test scenes × 3 trials under every named shift, camera perception; resumable
	$(PY) benchmarks/robustness.py --db sqlite:///runs/bench.db
	$(MAKE) bench-speed

# issue 36: every learner's update against its jitted reference (one thread, then two), and
# the whole loop (the ladder's ddpg and tqc on rung 1, vgpa default episodes); against the
# code before it: git worktree add ../before ca376f8 && make bench-speed AGAINST=../before
AGAINST ?=
bench-speed: setup
	$(PY) benchmarks/learner_speed.py
	$(PY) benchmarks/loop_speed.py $(if $(AGAINST),--against $(AGAINST) --rounds 2)

# the YOLO11 detector end to end: dataset, ≤ 18 min of training, the perception benchmark on
# the held-out test suite for it and for the colour detector (same frames, same process kind)
YOLO_RUN ?= yolo11n-fruit-crop160
bench-yolo: setup yolo-setup
	$(VGPA) detector dataset --suite scenarios/train --out runs/datasets/fruit-crop160 --images 2400 --seed 0 --crop 160
	$(YVENV)/bin/vgpa detector train --data runs/datasets/fruit-crop160/data.yaml --epochs 200 --imgsz 160 --max-minutes 18 --name $(YOLO_RUN)
	$(YPY) benchmarks/perception.py --suite scenarios --split test --detector yolo --weights runs/detectors/$(YOLO_RUN)/weights/best.pt --out reports/perception-yolo.json --noise-split test --noise-out reports/noise_model-yolo.json
	$(YPY) benchmarks/perception.py --suite scenarios --split test --detector color --out reports/perception-color-test.json --noise-split test --noise-out reports/noise_model-color-test.json

# issue 31: the push bench's re-decision on the 150-scene val, each arm on the pipeline's own
# trial budget (vgpa-ibrl's DAgger iterations x trials, then its fine-tuning trials), 3 seeds:
# the reference rows, DAgger from the scripted and from the privileged teacher, IBRL, RLPD
# (IBRL's number of gradient steps) and the residual from the scripted start; then the paired
# table (each arm against its start, trial by trial). About 40 min of one seed's DAgger + IBRL
# on 2 cores: 5 hours or more in all. Issue 20's and 25's minute-budget arms (ddpg, bc-ddpg,
# dagger-ddpg, tqc; --minutes N): docs/decisions/teacher.md.
BENCH_SEEDS ?= 0,1,2
bench-push: setup
	$(PY) -m pip install --quiet -e '.[contrib]'
	$(PY) benchmarks/initiation_set.py
	$(PY) benchmarks/push_bench.py --arm expert --seeds 0
	$(PY) benchmarks/push_bench.py --arm none --seeds 0
	$(PY) benchmarks/push_bench.py --arm teacher --seeds 0
	$(PY) benchmarks/push_bench.py --arm dagger --tag scripted --seeds $(BENCH_SEEDS)
	$(PY) benchmarks/push_bench.py --arm dagger --teacher privileged --tag privileged --seeds $(BENCH_SEEDS)
	$(PY) benchmarks/push_bench.py --arm ibrl --start dagger-chain-scripted --seeds $(BENCH_SEEDS)
	$(PY) benchmarks/push_bench.py --arm residual --start dagger-chain-scripted --seeds $(BENCH_SEEDS)
	$(PY) benchmarks/push_bench.py --arm rlpd --start dagger-chain-scripted --seeds $(BENCH_SEEDS) --config '{"start": {"finetune": {"trials": 625}}}'
	$(PY) benchmarks/push_bench.py --table --db sqlite:///runs/push_bench.db --json-dir reports/push_bench

# issue 16: VGPA, NO-VG, NO-PAES and vgpa-demo at seeds 0-4, HAC and flat at 0-2, on the
# default preset, then Table I, Fig. 2, Fig. 3 and the claims (about 9 hours on 2 cores at
# ~20 min per run with 2 at once; a re-run resumes: finished runs are skipped)
bench-sweep: setup
	$(PY) benchmarks/sweep.py --methods vgpa,no-vg,no-paes,vgpa-demo --preset default --seeds 0-4 --workers 2 --eval-perception state,camera --db sqlite:///runs/sweep.db
	$(PY) benchmarks/sweep.py --methods hac,flat --preset default --seeds 0-2 --workers 2 --eval-perception state,camera --db sqlite:///runs/sweep.db

clean:
	rm -rf $(VENV) $(YVENV) runs reports
