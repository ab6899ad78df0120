# make demo / make test / make test-fast create .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test,bench,mcap,view,notebook,mujoco,hardware]"
	# compile ahead every controller's single-run loops, so the first `run` does not (README)
	$(BIN)/passivelink warmup --parts run
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/passivelink reproduce --out out/demo

# Everything: the simulated tiers on all cores, then the real-time live runs one at a time (they
# judge what they recorded, but a second live run on the same cores would only add noise).
test: $(STAMP)
	$(BIN)/python -m pytest -m "not live" -n auto
	$(BIN)/python -m pytest -m live

# Everything except the real-time live runs (marker `live`), which depend on the machine's load.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not live and not slow" -n auto

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) out .pytest_cache
