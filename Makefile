# One command each: `make run` (set up + a default session through the ROS 2 graph), `make test`
# (`make test-fast`: the part that needs no DDS).
# Everything that starts DDS runs inside a private network namespace with only loopback up.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
# root: a plain network namespace; anyone else: a user namespace too (unshare -r)
UNSHARE := $(if $(filter 0,$(shell id -u)),unshare -n,unshare -rn)
NETNS  := $(UNSHARE) sh -c 'ip link set lo up && exec "$$0" "$$@"'
ARGS   ?=

.PHONY: setup run test test-fast bench clean
setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

run: setup
	$(NETNS) $(PY) -m rig.cli run $(ARGS)

# lint-imports checks the declared layers (pyproject.toml [tool.importlinter]) before any test runs
test: setup
	$(VENV)/bin/lint-imports --no-cache
	$(NETNS) $(PY) -m pytest -q

# everything that needs no DDS and no long run: the cores, the contract, the CLI's errors, the layers
test-fast: setup
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m pytest -q -m "not graph and not slow"

bench: setup
	$(NETNS) $(PY) bench/bench_graph.py

clean:
	rm -rf $(VENV) runs *.egg-info
