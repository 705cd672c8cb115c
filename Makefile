# Stencil Passes — set-up, demo, tests, packaging. Two commands do everything on a fresh
# machine: `make demo` and `make test` (both create .venv with pinned bpy on first use).

PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' blender_manifest.toml)
ZIP := dist/stencil_passes-$(VERSION).zip
OPENEXR := 3.5.3
WHEEL_PLATFORMS := manylinux_2_28_x86_64 win_amd64 macosx_11_0_arm64 macosx_10_15_x86_64
WHEEL_PYTHONS := 311 313
WHEELS := $(foreach p,$(WHEEL_PYTHONS),$(foreach plat,$(WHEEL_PLATFORMS),wheels/openexr-$(OPENEXR)-cp$(p)-cp$(p)-$(plat).whl))
SOURCES := $(shell find __init__.py blender_manifest.toml addon operators -name '*.py' -o -name '*.toml' 2>/dev/null)
# Newest 4.2 LTS and 4.5 LTS modules, for `make test-matrix`.
BPY_42 ?= 4.2.23
BPY_45 ?= 4.5.15

.PHONY: demo test dist bench test-matrix lint system-deps clean

demo: $(VENV)/.stamp system-deps
	$(PY) samples/demo.py

test: $(VENV)/.stamp system-deps $(ZIP)
	$(PY) -m pytest -q tests

dist: $(ZIP)

bench: $(VENV)/.stamp system-deps
	$(PY) bench/run.py

lint: $(VENV)/.stamp
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m ruff check addon operators tests bench samples __init__.py
	$(PY) -m mypy --follow-imports=silent addon/core

$(VENV)/.stamp: requirements.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { \
	  echo "error: $(PYTHON) not found. Blender 4.2-5.0's bpy module needs Python 3.11:"; \
	  echo "       install it (e.g. apt-get install python3.11 python3.11-venv, or pyenv install 3.11)"; \
	  echo "       or run: make PYTHON=/path/to/python3.11 ..."; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null || { \
	  v=$$($(PYTHON) -c 'import platform; print(platform.python_version())' 2>/dev/null || echo "not runnable"); \
	  echo "error: $(PYTHON) is Python $$v; bpy 5.0.1 needs Python 3.11 (make PYTHON=/path/to/python3.11 ...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	@touch $@

# Mesa's EGL and DRI drivers let the gpu module run headless (llvmpipe).
system-deps:
	@if ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' && ls /usr/lib/*/dri/*swrast_dri.so >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  echo "installing Mesa EGL/DRI (headless GPU)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 >/dev/null; \
	else \
	  echo "warning: Mesa EGL/DRI not found; install libegl1 libegl-mesa0 libgl1-mesa-dri (Debian/Ubuntu) for headless GPU"; \
	fi

wheels/openexr-$(OPENEXR)-cp%.whl:
	@mkdir -p wheels
	@py=$$(echo $* | cut -d- -f1); plat=$$(echo $* | cut -d- -f3-); \
	$(PY) -m pip download -q --no-deps --only-binary=:all: --python-version $$py --platform $$plat \
	  -d wheels OpenEXR==$(OPENEXR) || { echo "error: could not fetch OpenEXR $(OPENEXR) for cp$$py $$plat (is PyPI reachable?)"; exit 1; }
	@test -f $@ || { echo "error: OpenEXR wheel $@ was not fetched"; exit 1; }

$(ZIP): $(VENV)/.stamp $(WHEELS) $(SOURCES)
	@mkdir -p dist
	$(PY) $(VENV)/lib/python3.11/site-packages/bpy/5.0/scripts/addons_core/bl_pkg/cli/blender_ext.py build --source-dir . --output-dir dist
	$(PY) $(VENV)/lib/python3.11/site-packages/bpy/5.0/scripts/addons_core/bl_pkg/cli/blender_ext.py validate $(ZIP)

$(VENV)-%/.stamp:
	$(PYTHON) -m venv $(VENV)-$*
	$(VENV)-$*/bin/python -m pip install -q bpy==$(BPY_$(subst .,,$*)) OpenEXR==$(OPENEXR) pytest
	@touch $@

test-matrix: $(ZIP) $(VENV)-4.2/.stamp $(VENV)-4.5/.stamp
	@for v in 4.2 4.5; do echo "== bpy $$v"; $(VENV)-$$v/bin/python -m pytest -q tests || exit 1; done
	@echo "== bpy 5.0.1"; $(PY) -m pytest -q tests

clean:
	rm -rf out dist .pytest_cache
