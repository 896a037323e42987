# hiwe — set-up and everyday commands. `make demo` and `make test` work on a fresh Debian machine.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
export MUJOCO_GL ?= egl
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# Debian libraries MuJoCo needs for offscreen (software EGL) rendering (and libusb-1.0-0 for pyrealsense2, below).
DEB_GL := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libglvnd0

.PHONY: install sysdeps testdeps demo test test-fast lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,llm,vlm,train,eval,demos,viz,real]'
	touch $@

install: sysdeps $(VENV)/.installed  ## Python packages into .venv (+ Debian GL libraries when missing)

sysdeps:  ## install the offscreen-rendering libraries and pyrealsense2's libusb only when they are missing
	@if ! ldconfig -p | grep -q 'libEGL_mesa.so.0' || ! ldconfig -p | grep -q 'libEGL.so.1'; then \
		echo "installing Debian packages for offscreen rendering: $(DEB_GL)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(DEB_GL); \
	fi
	@if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then \
		echo "installing Debian's libusb-1.0-0 (pyrealsense2)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq libusb-1.0-0; \
	fi

testdeps:  ## the headless browser the report test screenshots report.html with (Debian's chromium), when missing
	@if ! command -v chromium >/dev/null; then \
		echo "installing Debian's chromium (headless screenshots of report.html in the tests)"; \
		$(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq \
			--no-install-recommends chromium; \
	fi

demo: install  ## one simulated episode on the offline default (lite pointer, rules planner, sensor-only world), video + picture
	$(BIN)/hiwe run --task pick_and_lift --seed 0 --output_dir outputs/demo

lint: install
	$(BIN)/ruff check src tests benchmarks

test: install testdeps lint  ## everything: lint + the whole test suite (slow tier included)
	$(BIN)/python -m pytest -q -p no:cacheprovider

test-fast: install  ## the fast tier only
	$(BIN)/python -m pytest -q -m "not slow"

bench: install  ## stage timings over 20 episodes -> BENCHMARKS.md
	$(BIN)/python benchmarks/bench_pipeline.py --episodes 20 --write BENCHMARKS.md

clean:
	rm -rf outputs .pytest_cache
