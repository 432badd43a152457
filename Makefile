# flexlink: the two commands a newcomer needs.
#   make demo   runs case (a) of the paper through the ROS node graph and analyses the bag
#   make test   runs the whole test suite (what CI runs)
# Both create .venv at the repository root on first use.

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

.PHONY: demo test bench lint clean venv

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

test: $(STAMP) $(EXAMPLES)
	$(BIN)/python -m pytest tests

bench: $(STAMP) $(EXAMPLES)
	$(BIN)/python bench/run_all.py

lint: $(STAMP)
	$(BIN)/python -m flake8 ros_ws/src tests bench docs examples

clean:
	rm -rf $(VENV) ros_ws/build ros_ws/install ros_ws/log
