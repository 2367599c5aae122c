# cimloc: two-command quick start (make demo, make test); make bench for benchmarks.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Debian packages the tests and the demo need: ngspice (device layer), libusb (Open3D's
# import), chromium (the report is checked in a headless browser).

.PHONY: demo test lint bench sysdeps venv clean

sysdeps:
	@missing=""; \
	command -v ngspice >/dev/null 2>&1 || missing="$$missing ngspice"; \
	ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing="$$missing libusb-1.0-0"; \
	command -v chromium >/dev/null 2>&1 || missing="$$missing chromium"; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev,device]'
	touch $(STAMP)

venv: sysdeps $(STAMP)

lint: venv
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

test: venv lint
	$(BIN)/python -m pytest -q

demo: venv
	$(BIN)/cimloc demo

bench: venv
	$(BIN)/python -m benchmarks $(if $(LOAD),--load $(LOAD))

clean:
	rm -rf $(VENV) outputs .pytest_cache
