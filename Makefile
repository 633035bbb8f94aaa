# make demo  — set everything up and run the main job end to end (SQLite under runs/)
# make test  — set everything up and run the test suite
# make bench — the benchmarks (numbers into reports/)
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
VGPA := $(VENV)/bin/vgpa
STAMP := $(VENV)/.installed

.PHONY: setup test demo bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# the exact CPU torch from this machine's disk; an unpinned one pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

test: setup
	$(PY) -m pytest -q

demo: setup
	$(VGPA) scenarios gen --out scenarios --seed 0
	$(VGPA) scenarios list scenarios/test
	$(VGPA) scenarios show scenarios/test/test-slight-000.json --png reports/scenes/test-slight-000.png
	$(VGPA) scenarios show scenarios/test/test-moderate-000.json --png reports/scenes/test-moderate-000.png
	$(VGPA) scenarios show scenarios/test/test-dense-000.json --png reports/scenes/test-dense-000.png
	$(VGPA) eval --baseline direct --suite scenarios/test --trials 3 --perception camera
	$(VGPA) eval --baseline scripted-push --suite scenarios/test --trials 3 --perception camera
	$(VGPA) report --out reports

bench: setup
	$(PY) benchmarks/env_throughput.py
	$(PY) benchmarks/perception.py --suite scenarios

clean:
	rm -rf $(VENV) runs reports
