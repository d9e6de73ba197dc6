# Two entry points: `make demo` (the main job on the built-in simulated orchard) and `make test`.
# Both set up everything on a fresh machine: the system library Open3D needs, a private virtual
# environment in .venv (our top-level package names, `datasets` above all, clash with other
# projects in a shared environment), and the package with its test extra; then the numba kernels (planner, controller, grid, odometry, localiser) are
# compiled into their disk cache, so that a user's first command does not spend seconds compiling.
VENV    := .venv
PY      := $(VENV)/bin/python
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
CACHE   ?= $(HOME)/.cache/orchard-slam
DEMO    := $(CACHE)/demo

.PHONY: setup demo test clean-demo

setup: $(STAMP)

$(STAMP): pyproject.toml
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ]; then (apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null; \
	  elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then (sudo apt-get update -qq && sudo apt-get install -y -qq libusb-1.0-0) >/dev/null; \
	  else echo "Open3D needs libusb-1.0-0: run 'sudo apt-get install libusb-1.0-0', then make again" >&2; exit 1; fi; \
	fi
	@[ -x $(PY) ] || python3 -m venv $(VENV)
	@$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	@$(PY) -m pip install -q --disable-pip-version-check -e '.[test]'
	@$(PY) -m navigation.planners.precompile >/dev/null
	@$(PY) -m navigation.precompile >/dev/null
	@$(PY) -m mapping.precompile >/dev/null
	@$(PY) -m slam.precompile >/dev/null
	@touch $(STAMP)

# The main job on the built-in default data: simulate the default orchard-rows run once (cached),
# map it (odometry, occupancy grid, cleanup; ATE against the simulator's ground truth), then plan
# a route on the cleaned map from where the robot started to where it ended and a coverage route of
# every lane between the tree rows it finds, localise the bag
# globally (no initial pose) in the simulator's map with AMCL against ground truth, and drive a
# two-stop mission on the built map in closed loop with the simulator, localised by AMCL.
demo: setup
	@if [ ! -f $(DEMO)/sim/summary.json ]; then \
	  rm -rf $(DEMO)/sim.partial && $(BIN)/orchard-sim --scenario orchard-rows --seed 1 -o $(DEMO)/sim.partial \
	  && rm -rf $(DEMO)/sim && mv $(DEMO)/sim.partial $(DEMO)/sim; fi
	$(BIN)/orchard-map $(DEMO)/sim/bag --ground-truth $(DEMO)/sim/ground_truth.tum -o $(DEMO)/map
	$(BIN)/orchard-plan --map $(DEMO)/map/map_clean.yaml -o $(DEMO)/plan \
	  --start $$(awk '!/^#/ {print $$2","$$3; exit}' $(DEMO)/map/trajectory.tum) \
	  --goal $$(awk '!/^#/ {p=$$2","$$3} END {print p}' $(DEMO)/map/trajectory.tum)
	$(BIN)/orchard-plan --map $(DEMO)/map/map_clean.yaml --rows -o $(DEMO)/rows \
	  --start $$(awk '!/^#/ {print $$2","$$3; exit}' $(DEMO)/map/trajectory.tum)
	$(BIN)/orchard-localize $(DEMO)/sim/bag --map $(DEMO)/sim/ground_truth_map.yaml --ground-truth $(DEMO)/sim/ground_truth.tum -o $(DEMO)/localize
	$(BIN)/orchard-navigate --map $(DEMO)/map/map_clean.yaml --waypoints examples/demo_waypoints.yaml --sim -o $(DEMO)/navigate
	@echo "demo results in $(DEMO): sim/overview.png, map/map.png, map/trajectory.png, plan/plan.png, rows/plan.png, localize/localization.png, navigate/navigation.png"

test: setup
	$(PY) -m pytest -n 2 -q

clean-demo:
	rm -rf $(DEMO)
