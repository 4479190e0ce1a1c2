# Two set-up commands (README): `make demo` runs the main job, `make test` runs the tests.
# Both create the virtual environment in .venv and install the project into it on first use.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test check reliability bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/pip install --quiet --no-deps 'MAVProxy==1.8.75'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/uuv-autopilot demo

# The suite runs on two pytest-xdist workers, a test file per worker at a time (module fixtures
# fly once): most of its time is real-time SITL flights that wait on the vehicle's clock, so two
# at once overlap on 2 cores (10 -> 5 minutes). TEST_JOBS=0 runs it in one process.
TEST_JOBS ?= 2

test: $(STAMP)
	$(BIN)/ruff check autopilot sim tests
	$(BIN)/mypy
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadfile; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo 'pytest collected no tests' >&2; exit 1; fi; exit $$rc

# The fast inner loop (under a minute on 2 cores): lint, types, and the unit tests only. Left out:
# the `integration` and `slow` markers, and the offline study's test files, whose module fixtures
# fly the study (tens of seconds); `make test` runs everything.
CHECK_PYTEST := -m "not integration and not slow" --ignore=tests/test_study.py --ignore=tests/test_montecarlo.py

check: $(STAMP)
	$(BIN)/ruff check autopilot sim tests
	$(BIN)/mypy
	$(BIN)/python -m pytest -q $(CHECK_PYTEST); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo 'pytest collected no tests' >&2; exit 1; fi; exit $$rc

# The reliability suite alone: spoofed stamps and fixes, forged sources, floods, fuzz, failing
# disks, flooded logs (tests marked `reliability`; `make test` runs them too).
reliability: $(STAMP)
	$(BIN)/python -m pytest -q -m reliability; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo 'pytest collected no tests' >&2; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(BIN)/uuv-autopilot bench

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache build *.egg-info
