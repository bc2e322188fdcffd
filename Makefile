# flexarm developer tasks.  Everything runs from a virtual environment that the
# targets create on first use, so a machine with only Python 3.11+ is enough.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results

.PHONY: demo test test-long test-portable bench lint install clean readme-img

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/flexarm reproduce --out $(OUT)

# the README's animation is reproduce's own (not drawn by hand)
readme-img: demo
	cp $(OUT)/animation_sine.gif docs/img/animation_sine.gif

# two workers (pytest-xdist), the machine's two cores: on a fresh machine most of the
# time is numba compiling kernels, and the workers compile different ones side by side
TEST_WORKERS ?= 2

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

# the long checks, kept out of the suite's 10 minutes; CI runs them after make test: the
# rig design across the arm family of issue 21 (tests/test_family.py, some 3 minutes of
# designs on two cores) and the tests marked long (oracle comparisons, long holds)
test-long: $(STAMP)
	$(BIN)/python -m pytest -q -m 'matrix or long' tests

# the tests of iterative designs (the closed-loop plan, the rig section of reproduce) on
# numba's generic CPU target, in a cache of their own: machine code without this CPU's
# instructions (FMA, AVX) rounds differently, as another machine's would (issue 24)
test-portable: $(STAMP)
	NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR=$(CURDIR)/.cache/numba-generic \
		$(BIN)/python -m pytest -q -m 'not matrix' tests/test_closed_loop_plan.py \
		tests/test_reproduce_rig.py

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples

clean:
	rm -rf $(VENV) results .pytest_cache
