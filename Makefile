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
SOURCES := $(shell find __init__.py blender_manifest.toml addon operators farm -name "*.py" -o -name "*.toml" -o -name "*.js" 2>/dev/null)
# Newest 4.2 LTS, 4.5 LTS, 5.2 LTS and 5.3 modules, for `make test-matrix`. Blender 5.1+
# runs Python 3.13: found on the PATH, or installed by pyenv, or given as PYTHON313=...
BPY_42 ?= 4.2.23
BPY_45 ?= 4.5.15
BPY_52 ?= 5.2.4
BPY_53 ?= 5.3.0
PYTHON313 ?= $(firstword $(wildcard $(shell pyenv root 2>/dev/null)/versions/3.13*/bin/python3.13) $(shell python3.13 -c "import sys; print(sys.executable)" 2>/dev/null))

.PHONY: demo gallery test dist bench test-matrix lint system-deps clean

demo: $(VENV)/.stamp system-deps
	$(PY) samples/demo.py

gallery: $(VENV)/.stamp system-deps
	$(PY) samples/gallery.py

test: $(VENV)/.stamp system-deps $(ZIP)
	$(PY) -m pytest -q tests

dist: $(ZIP)

bench: $(VENV)/.stamp system-deps
	$(PY) bench/run.py

lint: $(VENV)/.stamp
	$(PY) -m pip install -q -r requirements-dev.txt
	$(PY) -m ruff check addon operators tests bench samples __init__.py
	$(PY) -m mypy --follow-imports=silent addon operators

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

$(VENV)-4.%/.stamp:
	$(PYTHON) -m venv $(VENV)-4.$*
	$(VENV)-4.$*/bin/python -m pip install -q bpy==$(BPY_4$*) OpenEXR==$(OPENEXR) pytest
	@touch $@

$(VENV)-5.%/.stamp:
	@test -n "$(PYTHON313)" || { echo "error: bpy 5.$* needs Python 3.13, and no python3.13 was found:"; \
	  echo "       install it (pyenv install 3.13, or apt-get install python3.13) or run make PYTHON313=/path/to/python3.13 test-matrix"; exit 1; }
	$(PYTHON313) -m venv $(VENV)-5.$*
	$(VENV)-5.$*/bin/python -m pip install -q bpy==$(BPY_5$*) OpenEXR==$(OPENEXR) pytest
	@touch $@

test-matrix: $(ZIP) $(VENV)-4.2/.stamp $(VENV)-4.5/.stamp $(VENV)-5.2/.stamp $(VENV)-5.3/.stamp
	@for v in 4.2 4.5 5.2 5.3; do echo "== bpy $$v"; $(VENV)-$$v/bin/python -m pytest -q tests || exit 1; done
	@echo "== bpy 5.0.1"; $(PY) -m pytest -q tests

clean:
	rm -rf out dist .pytest_cache
