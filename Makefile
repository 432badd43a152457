# flexlink: the two commands a newcomer needs.
#   make demo   runs case (a) of the paper through the ROS node graph and analyses the bag
#   make test   runs the whole test suite (what CI runs)
#   make venv   only the install
# Each creates .venv at the repository root on first use and ends saying what to source for
# flexlink on PATH (. .venv/bin/activate).
#   make foxglove-app  installs Chromium (apt-get, if absent) and the Foxglove web app (npm ci)
#               for the headless-browser test (tests/test_foxglove_browser.py)

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := ros_ws/src/flexlink_msgs_py ros_ws/src/flexlink_plant \
	ros_ws/src/flexlink_impedance_controller
SETUP_FILES := $(foreach p,$(PACKAGES),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
PIP_FLAGS ?=
HEARTBEAT := $(PYTHON) tools/heartbeat.py --
# What to source for flexlink and the node executables on PATH (what install/setup.bash is
# to a ROS 2 workspace).
define print_activate
	@echo 'To put flexlink and the nodes on PATH in this shell (as install/setup.bash does in a ROS 2 workspace):'
	@echo '    . $(VENV)/bin/activate'
endef
# Isolate ROS traffic of tests and demos from other graphs on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: demo test test-fast bench lint clean venv foxglove-app

# The hint ends every install (the first make test or make demo too); make venv with nothing
# to install prints it alone.
venv: $(STAMP)
	$(if $(JUST_INSTALLED),,$(print_activate))

# One line per step, then pip's own output (PIP_FLAGS=--quiet for none): the first install
# downloads and unpacks about 150 packages (a few minutes on 2 cores). The long steps run
# through tools/heartbeat.py, which says "still running" after every 15 s of silence.
$(STAMP): requirements.txt constraints.txt $(SETUP_FILES)
	@if test -x $(BIN)/python; then echo '[1/4] $(VENV) exists, installing into it'; \
	else echo '[1/4] creating $(VENV) ($(PYTHON) -m venv $(VENV))'; \
		$(HEARTBEAT) $(PYTHON) -m venv $(VENV); fi
	@echo '[2/4] pip 23.2.1 into $(VENV)'
	@$(BIN)/python -m pip install --quiet --upgrade pip==23.2.1
	@echo '[3/4] the pinned dependencies (requirements.txt, resolved set constraints.txt):' \
		'ROS 2 Jazzy wheels, numpy, scipy, matplotlib, numba, ...;' \
		'after "Installing collected packages" pip unpacks them all (the longest part)'
	@$(HEARTBEAT) $(BIN)/python -m pip install $(PIP_FLAGS) -r requirements.txt -c constraints.txt
	@echo '[4/4] the three flexlink packages, editable, their executables linked into $(BIN)/'
	@$(HEARTBEAT) $(BIN)/python -m pip install $(PIP_FLAGS) --no-deps --no-build-isolation \
		$(foreach p,$(PACKAGES),-e $(p))
	@# setup.cfg installs executables into lib/<package> (where ros2 run finds them);
	@# link them onto the venv's PATH too.
	@for p in $(notdir $(PACKAGES)); do for exe in $(VENV)/lib/$$p/*; do \
		test -f "$$exe" && ln -sf "../lib/$$p/$$(basename $$exe)" $(BIN)/; done; done
	@# examples/ (the example control law's package) importable from the venv
	@$(BIN)/python -c "import pathlib, sysconfig; pathlib.Path(sysconfig.get_paths()['purelib'], 'flexlink_examples.pth').write_text(str(pathlib.Path('examples').resolve()) + '\n')"
	@touch $(STAMP)
	@echo '$(VENV) is ready.'
	$(print_activate)
	$(eval JUST_INSTALLED := yes)

demo: $(STAMP)
	$(BIN)/flexlink run scenarios/case_a.yaml
	$(print_activate)

# With a Chromium on the machine, the test suite installs the app first (npm ci: 35 to 50 s
# measured here) so the browser test runs; without one, or offline, that test is skipped.
# The suite runs on two pytest-xdist worker processes (TEST_WORKERS=2, what CI runs), each in a
# ROS domain of its own (tests/conftest.py); the tests of a module that share one module-scoped
# run stay on one worker (--dist loadgroup). TEST_WORKERS=0 runs it in one process (about twice
# as long; docs/contributing.md).
TEST_WORKERS ?= 2
test: $(STAMP)
	-@if { $(CHROMIUM_FOUND); } >/dev/null && command -v npm >/dev/null; then \
		$(MAKE) --no-print-directory $(FOXGLOVE_STAMP); fi
	$(BIN)/python -m pytest tests -n $(TEST_WORKERS) --dist loadgroup

# The process-free tests (tests/unit: no node, no subprocess, no worker process), not slow.
test-fast: $(STAMP)
	$(BIN)/python -m pytest tests/unit -m "not slow" -q

# The Foxglove web app the headless-browser test opens (tests/foxglove_app: the host page, and
# the packages of package-lock.json in node_modules, git-ignored) and a Chromium to open it in.
FOXGLOVE_APP := tests/foxglove_app
FOXGLOVE_STAMP := $(FOXGLOVE_APP)/node_modules/.installed
CHROMIUM_FOUND := command -v chromium || command -v chromium-browser || \
	command -v google-chrome || command -v google-chrome-stable
APT_GET := $(if $(filter 0,$(shell id -u)),,sudo )apt-get

foxglove-app: $(FOXGLOVE_STAMP)
	@{ $(CHROMIUM_FOUND); } >/dev/null || { \
		DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y --no-install-recommends chromium || \
		{ $(APT_GET) update && DEBIAN_FRONTEND=noninteractive \
		  $(APT_GET) install -y --no-install-recommends chromium; }; }

$(FOXGLOVE_STAMP): $(FOXGLOVE_APP)/package.json $(FOXGLOVE_APP)/package-lock.json
	cd $(FOXGLOVE_APP) && npm ci --no-audit --no-fund --ignore-scripts --loglevel=error
	touch $@

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

lint: $(STAMP)
	$(BIN)/python -m flake8 ros_ws/src tests bench docs examples tools
	$(BIN)/python -m mypy

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log $(FOXGLOVE_APP)/node_modules
