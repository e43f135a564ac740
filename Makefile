# sdjax: `make demo` and `make test` each create .venv (Python 3.12) when it is missing.
# Override the interpreter with `make PYTHON=/path/to/python3.12 ...`.
SHELL := /bin/bash
PYTHON ?= $(shell for c in python3.12 "$$(pyenv prefix 3.12.1 2>/dev/null)/bin/python3.12" /root/.pyenv/versions/3.12.1/bin/python3.12 /usr/bin/python3.12 python3; do \
            if command -v "$$c" >/dev/null 2>&1 && "$$c" -c 'import sys; sys.exit(0 if sys.version_info[:2] >= (3, 12) else 1)' 2>/dev/null; then echo "$$c"; break; fi; done)
PYTHON_ORACLE ?= $(shell for c in python3.11 /root/.pyenv/versions/3.11.7/bin/python3.11 python3; do \
            if command -v "$$c" >/dev/null 2>&1 && "$$c" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' 2>/dev/null; then echo "$$c"; break; fi; done)
VENV := .venv
VPY := $(VENV)/bin/python
ORACLE_VENV := .venv-oracle
DEMO_EXP ?= toy2d

.PHONY: demo test test-fast test-slow test-oracles venv venv-oracle bench clean help

help:
	@echo "make demo          create .venv, install sdjax, train + sample + evaluate the default experiment ($(DEMO_EXP))"
	@echo "make test          create .venv, install, run the test suite (and the oracle tests in .venv-oracle)"
	@echo "make test-slow     run the tests marked slow (the longer MJX checks) left out of make test"
	@echo "make test-oracles  run only the oracle tests (pytorch-kinematics, smplx) in a Python 3.11 venv"

$(VENV)/.installed: pyproject.toml
	@if [ -z "$(PYTHON)" ]; then echo "error: sdjax needs Python >= 3.12 (jax >= 0.11). Install one or pass PYTHON=/path/to/python3.12" >&2; exit 1; fi
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[dev,arm,warp]'
	$(VPY) -m pip install -q --no-deps gymnasium-robotics==1.4.2
	$(VPY) -m sdjax.robots.franka_assets
	@touch $@

venv: $(VENV)/.installed

$(ORACLE_VENV)/.installed: tests_oracle/requirements.txt
	@if [ -z "$(PYTHON_ORACLE)" ]; then echo "error: the oracle tests need Python 3.11 (torch CPU wheel); pass PYTHON_ORACLE=..." >&2; exit 1; fi
	@test -x $(ORACLE_VENV)/bin/python || $(PYTHON_ORACLE) -m venv $(ORACLE_VENV)
	$(ORACLE_VENV)/bin/python -m pip install -q -r tests_oracle/requirements.txt
	@touch $@

venv-oracle: $(ORACLE_VENV)/.installed

demo: venv
	$(VPY) -m sdjax.cli.demo --exp $(DEMO_EXP)

test: venv venv-oracle
	$(VPY) -m pytest -q -n 2 --dist loadfile tests
	$(VPY) -m pytest -q -p no:cacheprovider --nbmake experiments/notebooks
	$(MAKE) test-oracles

test-slow: venv
	$(VPY) -m pytest -q -n 2 --dist loadfile -m slow tests

test-fast: venv
	$(VPY) -m pytest -q -x tests

test-oracles: venv venv-oracle
	SDJAX_PYTHON=$(abspath $(VPY)) $(ORACLE_VENV)/bin/python -m pytest -q -p no:cacheprovider tests_oracle

clean:
	rm -rf $(VENV) $(ORACLE_VENV) runs
