# The two commands a new user needs:  make demo   and   make test
# Both do the whole set-up first (idempotent: a second run only checks a stamp file).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
PYTEST_ARGS ?=

.PHONY: setup demo test test-loop studies bench bench-peers clean-venv llvm

setup: $(STAMP)

# libLLVM >= 16 makes Mitsuba's fast llvm_ad_rgb variant usable (LLVM 14/15 abort the process).
# Installed only when apt-get exists, we are root, and no libLLVM >= 16 is present; otherwise the
# renderer falls back to scalar_rgb with a warning.
llvm:
	@found=; for f in /usr/lib/*/libLLVM-1[6-9]*.so* /usr/lib/*/libLLVM.so.1[6-9]* /usr/lib/llvm-1[6-9]/lib/libLLVM*.so*; do \
	  [ -e "$$f" ] && found=1; done; \
	if [ -n "$$found" ]; then \
	  echo "setup: libLLVM >= 16 found"; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  echo "setup: installing Debian's libllvm19 for Mitsuba's LLVM backend"; \
	  (apt-get install -y -qq libllvm19 >/dev/null 2>&1 || (apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq libllvm19 >/dev/null 2>&1)) \
	    || echo "setup: could not install libllvm19; rendering will use the slower scalar_rgb variant"; \
	else \
	  echo "setup: no libLLVM >= 16 and no apt-get as root; rendering will use the slower scalar_rgb variant"; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory llvm
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

demo: setup
	$(BIN)/3d43d demo

test: setup
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# The whole suite N times in a row (default 10), a log per run in runs/test-loop/; stops at the first failure.
N ?= 10
test-loop: setup
	@mkdir -p runs/test-loop
	@for i in $$(seq 1 $(N)); do \
	  $(BIN)/python -m pytest -rf -p no:cacheprovider $(PYTEST_ARGS) > runs/test-loop/run$$i.log 2>&1; rc=$$?; \
	  echo "run $$i rc=$$rc $$(tail -1 runs/test-loop/run$$i.log)"; [ $$rc = 0 ] || exit $$rc; \
	done

# Issue 13's measurements: every shipped study (the paper tables, then refinement and camera
# noise), one after another, then the ablation's seed repeats and the gap sweep's remaining
# variants (runs/studies, cache in runs/cache). Many CPU hours; every stage is cached, so running
# it again resumes where the last run stopped.
# STUDIES=... runs a subset; SWEEP= skips the sweeps.
STUDIES ?= unseen-categories seen-categories ablation view-count viewpoint refinement pose-noise
SWEEP   ?= studies/ablation-seeds.toml studies/gap.toml
studies: setup
	@for s in $(STUDIES); do echo "== study $$s"; $(BIN)/3d43d study studies/$$s.toml || exit 1; done
	@for w in $(SWEEP); do echo "== sweep $$w"; $(BIN)/3d43d sweep $$w || exit 1; done

bench: setup
	@for b in benchmarks/bench_*.py; do case $$b in *peers*) continue;; esac; echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Blender Cycles and a bare Mitsuba loop beside 3d43d render (installs bpy into .venv-bpy on first use)
bench-peers: setup
	$(BIN)/python benchmarks/bench_render_peers.py

clean-venv:
	rm -rf $(VENV)
