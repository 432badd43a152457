# flexlink: the two commands a newcomer needs.
#   make demo   runs case (a) of the paper through the ROS node graph and analyses the bag
#   make test   runs the whole test suite (what CI runs)
# Both create .venv at the repository root on first use.
#   make foxglove-app  installs Chromium (apt-get, if absent) and the Foxglove web app (npm ci)
#               for the headless-browser test (tests/test_foxglove_browser.py)

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# examples/ (the example control laws, docs/writing-a-controller.md) on the venv's path.
EXAMPLES := $(VENV)/.examples
PACKAGES := ros_ws/src/flexlink_msgs_py ros_ws/src/flexlink_plant \
	ros_ws/src/flexlink_impedance_controller
SETUP_FILES := $(foreach p,$(PACKAGES),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
# Isolate ROS traffic of tests and demos from other graphs on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: demo test bench lint clean venv foxglove-app

venv: $(STAMP) $(EXAMPLES)

$(STAMP): requirements.txt constraints.txt $(SETUP_FILES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==23.2.1
	$(BIN)/python -m pip install --quiet -r requirements.txt -c constraints.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation \
		$(foreach p,$(PACKAGES),-e $(p))
	# setup.cfg installs executables into lib/<package> (where ros2 run finds them);
	# link them onto the venv's PATH too.
	for p in $(notdir $(PACKAGES)); do for exe in $(VENV)/lib/$$p/*; do \
		test -f "$$exe" && ln -sf "../lib/$$p/$$(basename $$exe)" $(BIN)/; done; done
	touch $(STAMP)

$(EXAMPLES): $(STAMP)
	$(BIN)/python -c "import pathlib, sysconfig; pathlib.Path(sysconfig.get_paths()['purelib'], 'flexlink_examples.pth').write_text(str(pathlib.Path('examples').resolve()) + '\n')"
	touch $(EXAMPLES)

demo: $(STAMP) $(EXAMPLES)
	$(BIN)/flexlink run scenarios/case_a.yaml

# With a Chromium on the machine, the test suite installs the app first (npm ci: 35 to 50 s
# measured here) so the browser test runs; without one, or offline, that test is skipped.
test: $(STAMP) $(EXAMPLES)
	-@if { $(CHROMIUM_FOUND); } >/dev/null && command -v npm >/dev/null; then \
		$(MAKE) --no-print-directory $(FOXGLOVE_STAMP); fi
	$(BIN)/python -m pytest tests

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

bench: $(STAMP) $(EXAMPLES)
	$(BIN)/python bench/run_all.py

lint: $(STAMP)
	$(BIN)/python -m flake8 ros_ws/src tests bench docs examples

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log $(FOXGLOVE_APP)/node_modules
