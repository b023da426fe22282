# ground_height_corrector: the only set-up a developer or CI needs.
#
#   make test      # creates .venv with the pinned dependencies on first use, then tests
#
# Every target keeps ROS 2 traffic on this machine (loopback only) and on this
# project's own DDS domain.

VENV ?= .venv
PYTHON ?= python3
PYTEST_TIMEOUT ?= 900
PYTEST_FLAGS ?= -q -ra --timeout=$(PYTEST_TIMEOUT)

# ROS 2 isolation for every recipe (set before any rclpy import, as the tests do).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ROS_DOMAIN_ID ?= 57
export ROS_DOMAIN_ID
# Every test run gets a domain of its own, so that a demo, a benchmark or another test
# run on this machine cannot answer its estimates: 'auto' picks a free one per run and
# locks it (test/support/domain.py); a number is used as given, after the same checks.
TEST_ROS_DOMAIN_ID ?= auto
# Settings that would make DDS contact peers beyond the loopback range.
unexport ROS_STATIC_PEERS ROS_DISCOVERY_SERVER ROS_LOCALHOST_ONLY

VPY := $(VENV)/bin/python
CLI := $(VENV)/bin/ground-height-corrector
STAMP := $(VENV)/.ground_height_corrector.stamp
REQUIREMENTS := requirements.txt requirements-validation.txt
LINT_PATHS := ground_height_corrector test doc setup.py launch examples

.DEFAULT_GOAL := help
.PHONY: help venv test lint demo replay bench stress analyze validate clean distclean

help:
	@echo 'ground_height_corrector targets (the first use creates $(VENV) with pinned dependencies):'
	@echo '  make test       whole pytest suite, lint included, stress tests excluded'
	@echo '  make lint       flake8 with docstring checks (ament_flake8/ament_pep257 style)'
	@echo '  make demo       ground-height-corrector demo, recorded into out/demo/demo.mcap'
	@echo '  make replay     ground-height-corrector replay out/demo/demo.mcap --out out/replay'
	@echo '  make bench      python -m ground_height_corrector.bench'
	@echo '  make stress     the tests marked stress'
	@echo '  make analyze    ground-height-corrector analyze --out out/analyze'
	@echo '  make validate   ground-height-corrector validate --out out/validate (MuJoCo)'
	@echo '  make venv       only create or update $(VENV)'
	@echo '  make clean      remove build, test and output artefacts (keeps $(VENV))'
	@echo '  make distclean  clean, and remove $(VENV) too'
	@echo 'Variables: VENV=$(VENV) PYTHON=$(PYTHON) ROS_DOMAIN_ID=$(ROS_DOMAIN_ID)' \
	      'PYTEST_TIMEOUT=$(PYTEST_TIMEOUT)'

# The venv is (re)synchronised whenever a requirements file or the package metadata
# changes. The editable install keeps numba's on-disk cache next to the sources.
# --use-pep517 makes it a PEP 660 editable wheel, whose console scripts go to
# $(VENV)/bin; the legacy `setup.py develop` path would follow setup.cfg's ROS
# script_dir and put them in $(VENV)/lib/ground_height_corrector instead.
$(STAMP): $(REQUIREMENTS) setup.py setup.cfg package.xml
	@if [ ! -x '$(VPY)' ]; then \
	    if ! $(PYTHON) -c 'import venv, ensurepip' >/dev/null 2>&1; then \
	        echo "error: '$(PYTHON) -m venv' is not available on this machine." >&2; \
	        echo "       On Debian/Ubuntu install it first: apt-get install python3-venv" >&2; \
	        exit 1; \
	    fi; \
	    echo 'Creating $(VENV) with $(PYTHON)'; \
	    $(PYTHON) -m venv '$(VENV)' || exit 1; \
	fi
	@echo 'Installing the pinned dependencies into $(VENV) (about a minute the first time)'
	'$(VPY)' -m pip install --quiet --disable-pip-version-check $(addprefix -r ,$(REQUIREMENTS))
	'$(VPY)' -m pip install --quiet --disable-pip-version-check --no-build-isolation \
	    --use-pep517 -e '.[validation,plots]'
	@touch '$@'

venv: $(STAMP)

# numba checks a cached kernel against its own source file only, not against the
# modules it inlines: a kernel of lanes.py or state_aware.py would keep running the
# dynamics.py it was compiled with. So every cached kernel is dropped whenever a
# kernel module changes (a fresh clone has none to drop).
KERNEL_SOURCES := $(wildcard ground_height_corrector/model/*.py) ground_height_corrector/optimize.py
JIT_STAMP := ground_height_corrector/__pycache__/.kernel_sources.stamp
$(JIT_STAMP): $(KERNEL_SOURCES)
	@find ground_height_corrector -name '*.nbi' -delete -o -name '*.nbc' -delete
	@mkdir -p '$(@D)' && touch '$@'

test: $(STAMP) $(JIT_STAMP)
	ROS_DOMAIN_ID=$(TEST_ROS_DOMAIN_ID) '$(VPY)' -m pytest $(PYTEST_FLAGS) -m 'not stress' test

lint: $(STAMP)
	'$(VPY)' -m flake8 $(LINT_PATHS)

demo: $(STAMP) $(JIT_STAMP)
	'$(CLI)' demo --setting default,hard --swing-heights 0.03,0.04,0.05,0.06 --record out/demo/demo.mcap

replay: $(STAMP) $(JIT_STAMP)
	'$(CLI)' replay out/demo/demo.mcap --out out/replay

bench: $(STAMP) $(JIT_STAMP)
	'$(VPY)' -m ground_height_corrector.bench

stress: $(STAMP) $(JIT_STAMP)
	ROS_DOMAIN_ID=$(TEST_ROS_DOMAIN_ID) '$(VPY)' -m pytest $(PYTEST_FLAGS) -m stress test

analyze: $(STAMP) $(JIT_STAMP)
	'$(CLI)' analyze --out out/analyze

validate: $(STAMP) $(JIT_STAMP)
	'$(CLI)' validate --out out/validate

clean:
	rm -rf build install log out demo_output .pytest_cache .hypothesis ./*.egg-info
	find ground_height_corrector test -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf '$(VENV)'
