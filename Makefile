# Set-up and entry points. Both targets create .venv at the repository root, install the system
# OpenGL pieces when missing (OSMesa by default; Mesa's EGL as the second backend) and the
# package, and are fast the second time (stamp files).
#
#   make run    the main job on the built-in default scenario (render, detect, track, evaluate)
#   make test   the test suite

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= out/demo
STAMP  := $(VENV)/.stamp-install

.PHONY: run test setup system bench clean

setup: $(STAMP)

system: $(VENV)/.stamp-system

# apt only when a piece is missing, so a machine that has them needs no network or root.
$(VENV)/.stamp-system:
	@missing=""; \
	ldconfig -p | grep -q 'libOSMesa.so' || missing="$$missing libosmesa6"; \
	ldconfig -p | grep -q 'libEGL_mesa.so' || missing="$$missing libegl1 libegl-mesa0"; \
	$(PYTHON) -c 'import venv, ensurepip' 2>/dev/null || missing="$$missing python3-venv"; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@mkdir -p $(VENV) && touch $@

$(STAMP): pyproject.toml $(VENV)/.stamp-system
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,dask]'
	@touch $@

run: $(STAMP)
	$(VENV)/bin/tracksynth run demo --out $(OUT) --overwrite

test: $(STAMP)
	$(PY) -m pytest -n 2 -q

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache
