# satqnet: two commands on a machine with Python 3.11, git and make.
#
#   make run  [ARGS="--set time.horizon_s=600"]   the ROS 2 twin over the baseline
#   make test [TESTS=tests/test_earth.py] [PYTEST_ARGS="-k gmst"]   the test suite
#
# Both create what they need and reuse it on the next call:
#   .venv/        python3.11 venv with requirements.txt  (stamp .venv/.stamp)
#   build/ install/ log/  colcon workspace, symlink install (stamp install/.stamp)
# With the symlink install, edits to Python sources need no rebuild; a change
# to setup.py/setup.cfg/package.xml, a new launch or config file, or a new
# requirements.txt triggers one.

SHELL := /bin/bash
.SHELLFLAGS := -e -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= $(shell command -v python3.11 || command -v python3)
PIP_VERSION := 26.3
VENV := .venv
VENV_STAMP := $(VENV)/.stamp
BUILD_STAMP := install/.stamp
COLCON_ARGS ?=
ARGS ?=
TESTS ?= tests/
PYTEST_ARGS ?=

# DDS traffic never leaves the machine: Fast DDS gets the shipped loopback
# profile (shared memory + UDP on 127.0.0.1 only) and the discovery range
# SYSTEM_DEFAULT, as the nodes' main() would set them (not LOCALHOST: rmw then
# adds a UDP transport of its own that binds 0.0.0.0 and eth0; README "DDS").
# `make run SATQNET_DDS=multihost` opens it to other hosts (SUBNET). A fixed
# domain keeps `make run` and a separately started `ros2 topic echo` on the
# same bus. Tests pick their own ids per test (tests/conftest.py).
export SATQNET_DDS ?= loopback
ifeq ($(SATQNET_DDS),multihost)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= SUBNET
else
export FASTRTPS_DEFAULT_PROFILES_FILE := $(CURDIR)/config/dds/fastdds_loopback.xml
export ROS_AUTOMATIC_DISCOVERY_RANGE := SYSTEM_DEFAULT
unexport ROS_LOCALHOST_ONLY
endif
export ROS_DOMAIN_ID ?= 42
# numba keeps compiled kernels across processes here (gitignored).
export NUMBA_CACHE_DIR := $(CURDIR)/.numba_cache
export MPLBACKEND ?= Agg

# Files whose change means colcon must install again (for the interface
# package: its CMakeLists.txt and .msg/.srv/.action files, whose generated
# code lives in build/). Python modules are absent on purpose: the symlink
# install serves them from src/.
BUILD_INPUTS := colcon.meta $(wildcard config/*) $(shell find src \
	\( -name package.xml -o -name setup.py -o -name setup.cfg -o -name CMakeLists.txt \
	   -o -name '*.msg' -o -name '*.srv' -o -name '*.action' \
	   -o -path '*/resource/*' -o -path '*/launch/*' -o -path '*/config/*' \) \
	-type f 2>/dev/null)

# Every recipe that runs project code goes through this environment: the venv
# first (an underlay for the ROS packages that came as wheels), then the colcon
# install space over it.
IN_ENV := source $(VENV)/bin/activate && \
	export AMENT_PREFIX_PATH="$(CURDIR)/$(VENV)$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}" && \
	source install/setup.bash

.PHONY: help venv build browser run test clean distclean

# The venv and the install space hold absolute paths (shebangs, symlinks): a
# stamp written in another directory (a moved or copied tree) forces a remake.
# The build stamp also records the set of build inputs, so a removed launch or
# config file, which no timestamp reveals, forces a clean install too.
BUILD_STAMP_LINE := $(CURDIR) $(sort $(BUILD_INPUTS))
ifneq ($(wildcard $(VENV_STAMP)),)
ifneq ($(file < $(VENV_STAMP)),$(CURDIR))
.PHONY: $(VENV_STAMP)
endif
endif
ifneq ($(wildcard $(BUILD_STAMP)),)
ifneq ($(file < $(BUILD_STAMP)),$(BUILD_STAMP_LINE))
.PHONY: $(BUILD_STAMP)
endif
endif

help:
	@echo 'make run   [ARGS="--set time.horizon_s=600"]     satqnet twin --processes $$ARGS (the baseline)'
	@echo 'make test  [TESTS=tests/x.py] [PYTEST_ARGS=...]  ruff check, then python -m pytest $$TESTS'
	@echo 'make build                                       venv + colcon build only'
	@echo 'make clean | distclean                           drop build/ install/ log/ | also .venv and caches'

venv: $(VENV_STAMP)

build: $(BUILD_STAMP)

$(VENV_STAMP): requirements.txt
	@test -n "$(PYTHON)" || { echo "error: python3.11 (or python3) not on PATH" >&2; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || \
	  { echo "error: $(PYTHON) is not Python 3.11 (the ROS 2 Jazzy wheels are cp311)" >&2; exit 1; }
	@if [ -f $@ ] && [ "$$(cat $@)" != "$(CURDIR)" ]; then \
	  echo "$(VENV) was made in $$(cat $@): making it anew"; rm -rf $(VENV); fi
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip==$(PIP_VERSION)
	$(VENV)/bin/python -m pip install -q -r requirements.txt
	@echo "$(CURDIR)" > $@

# The interface package (ament_cmake + rosidl) finds the ROS 2 wheels' CMake
# packages and ament index under the venv root: both prefix paths name it.
$(BUILD_STAMP): $(VENV_STAMP) $(BUILD_INPUTS)
	@if [ -f $@ ] && [ "$$(cat $@)" != "$(BUILD_STAMP_LINE)" ]; then \
	  echo "install/ was made elsewhere or from other files: building anew"; rm -rf build install log; fi
	source $(VENV)/bin/activate && \
	  export AMENT_PREFIX_PATH="$(CURDIR)/$(VENV)$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}" && \
	  export CMAKE_PREFIX_PATH="$(CURDIR)/$(VENV)$${CMAKE_PREFIX_PATH:+:$$CMAKE_PREFIX_PATH}" && \
	  colcon build --symlink-install --base-paths src $(COLCON_ARGS)
	@echo "$(BUILD_STAMP_LINE)" > $@

# The twin: orbit, link-service and connectivity nodes as OS processes, the
# controller in this one (progress bar in sim time, summary table, run dir).
# The same numbers as `satqnet run` on the same config.
run: $(BUILD_STAMP)
	$(IN_ENV) && satqnet twin --processes $(ARGS)

# Headless Chromium + chromedriver (Debian packages) for the browser test of
# `satqnet view` (tests/test_viz_view.py); without root/apt the test is skipped.
browser:
	@if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then :; \
	elif command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  apt-get update -qq && apt-get install -y -qq chromium chromium-driver; \
	else echo "warning: no chromium/chromedriver and no root apt-get: the browser test will be skipped" >&2; fi

# The linter first (ruff.toml: pyflakes + pycodestyle), then the suite.
# pytest exits 5 when it collected nothing: that is a failure here, not a pass.
test: $(BUILD_STAMP) browser
	$(VENV)/bin/ruff check --no-cache .
	$(IN_ENV) && export SATQNET_REQUIRE_INSTALL=1 && set +e && \
	  python -m pytest -q -p no:cacheprovider $(TESTS) $(PYTEST_ARGS); rc=$$?; \
	  if [ "$$rc" -eq 5 ]; then echo "error: pytest collected no tests" >&2; exit 1; fi; \
	  exit $$rc

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV) .numba_cache .hypothesis .pytest_cache
