# The two set-up commands of the README. Each creates .venv, installs the package and the Debian
# libraries Qt needs (the machine is root), then runs. Everything else is a helper target.
# `make run` opens the window on the simulated rig; without a DISPLAY it uses a virtual screen.
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
QT_DEBS := libegl1 libgl1 libxkbcommon0 libfontconfig1 libdbus-1-3 xvfb xauth libxcb-icccm4 \
	libxcb-keysyms1 libxcb-cursor0 libxcb-image0 libxcb-render-util0 libxcb-xkb1 \
	libxkbcommon-x11-0 libxcb-shape0 libxcb-randr0 libxcb-xinerama0

.PHONY: run test demo bench debs clean

run: $(STAMP) debs
	@if [ -n "$$DISPLAY" ]; then $(BIN)/workbench gui; \
	else echo "no DISPLAY: starting the window on a virtual screen (xvfb-run)"; \
	xvfb-run -a -s "-screen 0 1600x1000x24" $(BIN)/workbench gui; fi

test: $(STAMP) debs
	$(BIN)/ruff check .
	QT_QPA_PLATFORM=offscreen $(BIN)/python -m pytest -n 2 --dist loadgroup -q --durations=15

demo: $(STAMP)
	$(BIN)/workbench demo --out demo-output

bench: $(STAMP)
	$(BIN)/python -m benchmarks

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || PY=python3; \
	if [ ! -x $(BIN)/python ]; then $${PY:-$(PY)} -m venv $(VENV) || python3 -m venv $(VENV); fi
	$(BIN)/python -m pip install -q uv && $(BIN)/uv pip install -q -p $(BIN)/python -e '.[test]' \
	  || $(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

# Installs what Qt's xcb platform and Xvfb need, only when something is missing.
debs:
	@missing=""; for p in $(QT_DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then echo "installing Debian packages:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; fi

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
